"""Material-point paths of the Ehlers kernel and the fit of its parameters to DEM curves.

CLI: `python -m micropolar_fem.calibration [--kind biaxial|triaxial] [--set beta=0.2 ...]
[--csv curves.csv]` prints the peak friction and dilatancy angles of a parameter set.

API (used by workflows to give the FEM the DEM's material, docs/design.md §8):

    element_test(params, kind="biaxial"|"triaxial", axial_strain_max=0.05, n_steps=200)
        -> dict(axial_strain, axial_stress, lateral_stress, volumetric_strain, stress_ratio,
                lateral_strain, mobilised_friction_deg, phi_peak_deg, psi_deg, status)
        Lateral stress -p0 held, axial strain e22 driven (compression negative). Plane-strain
        biaxial: e33 = 0, s11 = -p0; triaxial: s11 = s33 = -p0. Strains tension positive;
        the returned `axial_strain` and `volumetric_strain` are compression/contraction
        POSITIVE (as a lab curve); stress_ratio = sigma_axial / sigma_lateral (>= 1).

    peak_friction_angle(stress_ratio) -> deg,  sin phi = (R - 1)/(R + 1)
    dilatancy_angle(axial_strain, volumetric_strain, kind) -> deg, from the end slope of the
        volumetric curve, sin psi = -d ev / (2 d e1 - d ev)

    fit_ehlers_to_curves(axial_strain, stress_ratio, volumetric_strain, p, *, kind="biaxial",
                         lateral_strain=None, base=None, internal_length=None,
                         n_steps=150, fit_softening=True)
        -> (EhlersParams, report dict)
        axial_strain, volumetric_strain: compression/contraction positive, from the DEM
        history (same convention as element_test's output); stress_ratio = axial/lateral
        stress; p the confining pressure [N/mm^2]; lateral_strain compression positive too
        (a lateral expansion is negative; DEM histories in the tension-positive convention
        must be negated). Elastic constants from the initial slope
        (E_plane-strain or E) and, if given, the lateral strain (Poisson's ratio, else 0.25);
        beta from the peak friction angle (by integrating the model's own path of the same
        kind, as plane strain has no closed form; base's hardening law is kept in shape:
        beta0/beta, beta_res/beta, xi_h, xi_s), psi2 from the dilatancy angle. Other
        parameters (gamma, m, alpha, c_m, l) come from `base` (default_sand()) or
        internal_length. fit_softening also fits beta_res (friction at the curve's end) and
        xi_h (strain at the peak). Report keys: phi/psi/phi_end/peak_strain targets and fits,
        E, nu, iterations.
"""

from __future__ import annotations

import math

import numpy as np

from common.config import ConfigError, cli_main
from common.h5meta import atomic_write_text

from .ehlers import (
    EhlersParams,
    beta_for_friction_angle,
    beta_peak,
    default_sand,
    friction_angle_triaxial,
)
from .return_map import reduced_update


def element_test(params: EhlersParams, kind: str = "biaxial", axial_strain_max: float = 0.05,
                 n_steps: int = 200, max_iter: int = 30) -> dict:
    """Strain-driven axial compression at one material point with the lateral stress held."""
    if kind not in ("biaxial", "triaxial"):
        raise ValueError(f"kind must be 'biaxial' or 'triaxial', got {kind!r}")
    params.validate()
    pp = params.pack()
    p = params.p0
    free = [0] if kind == "biaxial" else [0, 2]  # stress-controlled components
    er = np.zeros(6)
    ep = np.zeros(6)
    xi = 0.0
    out = {k: [0.0] for k in ("axial_strain", "volumetric_strain", "lateral_strain")}
    out["axial_stress"] = [p]
    out["lateral_stress"] = [p]
    status = []
    de = -axial_strain_max / n_steps
    for _ in range(n_steps):
        er_new = er.copy()
        er_new[1] += de
        # guess the lateral strain from the last step, then Newton on s_lateral = -p
        for _k in range(max_iter):
            st, sig, Cr, ep_new, xi_new, _ = reduced_update(er_new, ep, xi, pp)
            res = np.array([sig[i] + p for i in free])
            if st < 0:
                break
            if np.all(np.abs(res) <= 1e-10 * max(p, 1.0)):
                break
            K = Cr[np.ix_(free, free)]
            er_new[free] -= np.linalg.solve(K, res)
        if st < 0:
            raise RuntimeError(f"return mapping failed at axial strain {er_new[1]:.4g}")
        er, ep, xi = er_new, ep_new, xi_new
        status.append(st)
        out["axial_strain"].append(-er[1])
        out["axial_stress"].append(-sig[1])
        out["lateral_stress"].append(-sig[0])
        out["volumetric_strain"].append(-(er[0] + er[1] + er[2]))
        out["lateral_strain"].append(-er[0])
    res = {k: np.array(v) for k, v in out.items()}
    res["status"] = np.array(status)
    R = res["axial_stress"] / res["lateral_stress"]
    res["stress_ratio"] = R
    res["mobilised_friction_deg"] = np.degrees(np.arcsin((R - 1.0) / (R + 1.0)))
    res["phi_peak_deg"] = float(res["mobilised_friction_deg"].max())
    res["psi_deg"] = dilatancy_angle(res["axial_strain"], res["volumetric_strain"], kind,
                                     res["lateral_strain"])
    return res


def peak_friction_angle(stress_ratio) -> float:
    """Mohr-Coulomb peak friction angle [deg] from sigma_1/sigma_3 (both compressive)."""
    R = float(np.max(stress_ratio))
    return math.degrees(math.asin((R - 1.0) / (R + 1.0)))


def dilatancy_angle(axial_strain, volumetric_strain, kind: str = "biaxial",
                    lateral_strain=None, window: float = 0.2) -> float:
    """Dilatancy angle [deg] from the end of the volumetric curve (strains compression
    positive): sin psi = -d ev / (2 d e1 - d ev) (Vermeer & de Borst 1984; plane strain:
    -(de1 + de3)/(de1 - de3); triaxial with de2 = de3 the same expression), the median over
    the last `window` fraction of the path after the maximum contraction."""
    e1 = np.asarray(axial_strain, float)
    ev = np.asarray(volumetric_strain, float)
    i0 = int(np.argmax(ev))  # maximum contraction
    if i0 >= len(e1) - 3:
        return 0.0
    tail = max(3, int(window * (len(e1) - i0)))
    de1 = np.diff(e1[i0:])[-tail:]
    dev = np.diff(ev[i0:])[-tail:]
    s = -dev / (2.0 * de1 - dev)
    s = float(np.median(np.clip(s, -1.0, 1.0)))
    return math.degrees(math.asin(s))


# fit levels, tried in this order until one converges (each matches φ_peak and ψ):
#   softening          beta, psi2 and, from the curve's shape, beta_res (end friction) and
#                      xi_h (strain at the peak)
#   peak_dilatancy     beta, psi2; base's hardening/softening shape kept
#   perfectly_plastic  beta, psi2; beta0 = beta_res = beta, xi_h = xi_s = 0 (no softening)
FIT_LEVELS = ("softening", "peak_dilatancy", "perfectly_plastic")
FIT_BOUNDS = {"phi_deg": (5.0, 60.0), "psi2": (0.0, 0.9), "beta_res/beta": (0.5, 1.0),
              "xi_h": (1e-4, 0.1)}


def curve_targets(axial_strain, stress_ratio, volumetric_strain, kind="biaxial",
                  lateral_strain=None, smooth: int = 5) -> dict:
    """φ_peak, ψ, friction at the end and strain at the peak of a lab-like curve; the peak
    and end values from the running median of `smooth` samples of R (noise on a DEM curve
    would bias max R upwards)."""
    e1 = np.asarray(axial_strain, float)
    R = np.asarray(stress_ratio, float)
    Rs = _running_median(R, smooth) if smooth > 1 and len(R) > 2 * smooth else R
    mob = np.degrees(np.arcsin(np.clip((Rs - 1.0) / (Rs + 1.0), -1.0, 1.0)))
    ipk = int(np.argmax(Rs))
    return {"phi": peak_friction_angle(Rs), "psi": dilatancy_angle(e1, volumetric_strain, kind,
                                                                  lateral_strain),
            "phi_end": float(mob[-1]), "peak_strain": float(e1[ipk]), "i_peak": ipk}


def _running_median(x, k):
    h = k // 2
    return np.array([np.median(x[max(0, i - h): i + h + 1]) for i in range(len(x))])


def fit_ehlers_to_curves(axial_strain, stress_ratio, volumetric_strain, p: float, *,
                         kind: str = "biaxial", lateral_strain=None,
                         base: EhlersParams | None = None, internal_length: float | None = None,
                         n_steps: int = 150, fit_softening: bool = True,
                         targets: dict | None = None) -> tuple[EhlersParams, dict]:
    """Ehlers parameters reproducing the DEM's stiffness, peak friction and dilatancy angles.

    See the module docstring. The friction and dilatancy parameters are solved so that the
    model's own element test (same kind, same p) gives the DEM's phi_peak and psi: a damped
    fixed-point iteration on beta (tan phi ratio, started at the triaxial closed form) and on
    psi2 (sin psi ratio), every parameter kept inside FIT_BOUNDS. A parameter set whose
    element test fails (return mapping) is backtracked halfway towards the last one that
    worked. Levels FIT_LEVELS are tried in order (with fit_softening False the first is
    skipped); the first that converges is returned, else the best one with
    report["converged"] False; RuntimeError only if every level failed. Report: level,
    fitted (names of the fitted parameters), attempts (level, outcome), targets, fits."""
    base = base or default_sand()
    e1 = np.asarray(axial_strain, float)
    R = np.asarray(stress_ratio, float)
    ev = np.asarray(volumetric_strain, float)
    if not (len(e1) == len(R) == len(ev) and len(e1) >= 5):
        raise ValueError("axial_strain, stress_ratio, volumetric_strain: equal lengths >= 5")
    if not p > 0:
        raise ValueError(f"p must be > 0, got {p}")
    if not (np.all(np.isfinite(e1)) and np.all(np.isfinite(R)) and np.all(np.isfinite(ev))):
        raise ValueError("the curves contain non-finite values")
    tg = curve_targets(e1, R, ev, kind, lateral_strain)
    if targets:   # a calibration point other than the curve's peak (e.g. the band onset)
        tg.update({k: float(v) for k, v in targets.items() if k in tg})
        tg["i_peak"] = int(min(np.searchsorted(e1, tg["peak_strain"]), len(e1) - 1))
    # elastic: the first 30 % of the rise of the deviatoric stress q = p (R - 1)
    q = p * (R - 1.0)
    ipk = tg["i_peak"]
    sel = np.flatnonzero(q[: ipk + 1] <= 0.3 * q[ipk])
    sel = sel[sel > 0] if len(sel) > 1 else np.arange(1, min(4, len(e1)))
    slope = float(np.polyfit(e1[np.r_[0, sel]], q[np.r_[0, sel]], 1)[0])
    if not slope > 0:
        raise ValueError(f"the curve's initial slope dq/de1 = {slope:.4g} is not positive")
    nu = 0.25
    if lateral_strain is not None:
        el = np.asarray(lateral_strain, float)
        dnu = -float(np.polyfit(e1[np.r_[0, sel]], el[np.r_[0, sel]], 1)[0])
        # plane strain: -de_lat/de_ax = nu/(1 - nu); triaxial: nu
        nu = dnu / (1.0 + dnu) if kind == "biaxial" else dnu
        nu = min(max(nu, 0.0), 0.49)
    E = slope * (1.0 - nu * nu) if kind == "biaxial" else slope  # plane-strain modulus
    mu = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    kw = base.as_dict()
    kw.update(lam=lam, mu=mu, mu_c=base.mu_c / base.mu * mu, p0=p)
    if internal_length is not None:
        kw["l"] = internal_length
    ctx = dict(kw=kw, base=base, kind=kind, tg=tg, e_el=q[ipk] / slope,
               e_max=max(float(e1.max()), 0.02), e_end=float(e1[-1]), n_steps=n_steps)
    attempts, best = [], None
    for level in FIT_LEVELS[0 if fit_softening else 1:]:
        try:
            prm, hist, conv = _fit_level(level, ctx)
        except RuntimeError as err:
            attempts.append({"level": level, "outcome": f"failed: {err}"})
            continue
        last = hist[-1]
        miss = abs(last["phi_peak"] - tg["phi"]) + abs(last["psi"] - tg["psi"])
        attempts.append({"level": level, "outcome": "converged" if conv else
                         f"not converged in {len(hist)} iterations (|dphi| + |dpsi| = "
                         f"{miss:.3g} deg)"})
        if best is None or conv or miss < best[3]:
            best = (level, prm, hist, miss, conv)
        if conv:
            break
    if best is None:
        raise RuntimeError("Ehlers fit failed at every level: "
                           + "; ".join(f"{a['level']}: {a['outcome']}" for a in attempts))
    level, prm, hist, _, conv = best
    prm.validate()
    last = hist[-1]
    fitted = ["lam", "mu", "mu_c", "beta", "beta0", "beta_res", "psi2"]
    if level == "softening":
        fitted += [n for n, on in (("xi_h", last["fit_peak"]),) if on]
    fit_res = level == "softening" and last["fit_res"]
    report = dict(phi_target_deg=tg["phi"], psi_target_deg=tg["psi"], E=E, nu=nu,
                  phi_end_target_deg=tg["phi_end"], peak_strain_target=tg["peak_strain"],
                  iterations=hist, phi_fit_deg=last["phi_peak"], psi_fit_deg=last["psi"],
                  phi_end_fit_deg=last["phi_end"], peak_strain_fit=last["peak_strain"],
                  fitted_softening=fit_res,
                  fitted_peak_strain=level == "softening" and last["fit_peak"],
                  level=level, converged=conv, fitted=fitted, attempts=attempts)
    return prm, report


def _fit_level(level: str, ctx: dict):
    """One level of the fit: (params, iteration history, converged)."""
    base, tg, kw = ctx["base"], ctx["tg"], dict(ctx["kw"])
    plastic = level == "perfectly_plastic"
    r0 = 1.0 if plastic else base.beta0 / base.beta      # hardening law kept in shape
    rr = 1.0 if plastic else base.beta_res / base.beta
    xi_h = 0.0 if plastic else base.xi_h
    xi_s = 0.0 if plastic else base.xi_s
    fit_res = level == "softening" and xi_s > 0 and tg["phi_end"] < tg["phi"] - 0.5
    if level == "softening" and tg["phi_end"] >= tg["phi"] - 0.5:
        rr = 1.0   # no softening after the peak in the curve: beta_res = beta (plastic flow)
    fit_peak = level == "softening" and xi_h > 0
    ab = (base.alpha, base.gamma, base.m)
    lo_phi, hi_phi = FIT_BOUNDS["phi_deg"]
    b_lo, b_hi = (beta_for_friction_angle(a, *ab) for a in (lo_phi, hi_phi))
    rr_lo = max(FIT_BOUNDS["beta_res/beta"][0], 1.01 * math.sqrt(base.alpha / 2.0) / b_hi)
    p2_lo, p2_hi = FIT_BOUNDS["psi2"]
    xh_lo, xh_hi = FIT_BOUNDS["xi_h"]
    clip = lambda v, a, b: float(min(max(v, a), b))  # noqa: E731
    b = clip(beta_for_friction_angle(min(max(tg["phi"], lo_phi), hi_phi), *ab), b_lo, b_hi)
    psi2 = clip(base.psi2, p2_lo, p2_hi)
    if fit_peak:
        xi_h = clip(xi_h, xh_lo, xh_hi)
    tol_phi, tol_psi, tol_end, tol_pk = 0.05, 0.1, 0.1, 0.03
    hist, good, backtracks = [], None, 0
    for _ in range(40):
        trial = (b, psi2, rr, xi_h)
        kw.update(beta=b, beta0=r0 * b, beta_res=rr * b, psi2=psi2, xi_h=xi_h, xi_s=xi_s)
        prm = EhlersParams(**kw)
        try:
            prm.validate()
            res = element_test(prm, ctx["kind"], axial_strain_max=ctx["e_max"],
                               n_steps=ctx["n_steps"])
        except (RuntimeError, ValueError, np.linalg.LinAlgError) as err:
            backtracks += 1
            if good is None or backtracks > 8:
                raise RuntimeError(f"element test failed ({err}) at beta={b:.4g}, "
                                   f"psi2={psi2:.3g}, beta_res/beta={rr:.3g}, xi_h={xi_h:.3g}"
                                   ) from err
            b, psi2, rr, xi_h = (0.5 * (g + t) for g, t in zip(good, trial, strict=True))
            continue
        good, good_prm = trial, prm
        m_pk = _peak_strain(res["axial_strain"], res["stress_ratio"])
        m_end = float(np.interp(ctx["e_end"], res["axial_strain"],
                                res["mobilised_friction_deg"]))
        hist.append(dict(beta=b, psi2=psi2, beta_res=rr * b, xi_h=xi_h,
                         phi_peak=res["phi_peak_deg"], psi=res["psi_deg"], phi_end=m_end,
                         peak_strain=m_pk, fit_res=fit_res, fit_peak=fit_peak))
        dphi = tg["phi"] - res["phi_peak_deg"]
        dpsi = tg["psi"] - res["psi_deg"]
        dend = tg["phi_end"] - m_end if fit_res else 0.0
        dpk = ((tg["peak_strain"] - m_pk) / max(tg["peak_strain"], 1e-12) if fit_peak
               else 0.0)
        if (abs(dphi) < tol_phi and abs(dpsi) < tol_psi and abs(dend) < tol_end
                and abs(dpk) < tol_pk):
            return prm, hist, True
        # damped fixed-point updates with the leading-order sensitivities, inside the bounds
        b = clip(b * clip(_tan_ratio(tg["phi"], res["phi_peak_deg"]), 0.8, 1.25), b_lo, b_hi)
        sp = math.sin(math.radians(res["psi_deg"]))
        if sp > 1e-3:
            f = math.sin(math.radians(max(tg["psi"], 0.0))) / sp
            psi2 = clip(psi2 * clip(f, 0.5, 2.0), p2_lo, p2_hi)
        else:
            psi2 = clip(psi2 + 0.1 * math.copysign(1.0, dpsi), p2_lo, p2_hi)
        if fit_res:
            rr = clip(rr * clip(_tan_ratio(tg["phi_end"], m_end), 0.8, 1.25), rr_lo, 1.0)
        if fit_peak and m_pk > ctx["e_el"]:
            f = max(tg["peak_strain"] - ctx["e_el"], 1e-6) / (m_pk - ctx["e_el"])
            xi_h = clip(xi_h * clip(f, 0.2, 5.0), xh_lo, xh_hi)
    return good_prm, hist, False


def _peak_strain(e1, R, fraction: float = 0.995) -> float:
    """Strain where R first reaches `fraction` of its maximum (the peak of a softening
    curve; where a hardening-to-plastic curve saturates)."""
    R = np.asarray(R, float)
    lo = R[0]
    return float(e1[int(np.argmax(R >= lo + fraction * (R.max() - lo)))])


def _tan_ratio(target_deg, model_deg):
    t = math.tan(math.radians(min(max(target_deg, 1.0), 80.0)))
    return t / math.tan(math.radians(min(max(model_deg, 1.0), 80.0)))


def _parse_assignments(items) -> dict:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ConfigError("--set", it, "NAME=VALUE with NAME a field of EhlersParams")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = int(v) if k.strip() in ("max_iter", "max_substeps") else float(v)
        except ValueError as err:
            raise ConfigError(k.strip(), v, "a number") from err
    return out


@cli_main
def main(argv=None):
    """Element test of an Ehlers parameter set: peak friction and dilatancy angles.

    python -m micropolar_fem.calibration [--kind biaxial|triaxial] [--strain 0.2]
        [--steps 400] [--set beta=0.2 --set psi2=0.3 ...] [--csv curves.csv]
    """
    import argparse

    ap = argparse.ArgumentParser(prog="python -m micropolar_fem.calibration",
                                 description=main.__doc__.splitlines()[0])
    ap.add_argument("--kind", default="biaxial", choices=("biaxial", "triaxial"))
    ap.add_argument("--strain", type=float, default=0.2, help="final axial strain")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help="override a field of the default set (repeatable)")
    ap.add_argument("--csv", help="write axial strain, stress ratio, volumetric strain")
    ap.add_argument("--plot", help="PNG of both paths (biaxial and triaxial) and the yield "
                                   "surface in the deviatoric plane")
    a = ap.parse_args(argv)
    if not (0 < a.strain <= 1):
        raise ConfigError("--strain", a.strain, "0 < strain <= 1")
    if a.steps < 1:
        raise ConfigError("--steps", a.steps, "an integer >= 1")
    prm = EhlersParams.from_dict({**default_sand().as_dict(), **_parse_assignments(a.set)})
    res = element_test(prm, a.kind, a.strain, a.steps)
    bmax, _ = beta_peak(prm)
    ipk = int(np.argmax(res["stress_ratio"]))
    print(f"{a.kind}: peak friction {res['phi_peak_deg']:.2f} deg at axial strain "
          f"{res['axial_strain'][ipk]:.4f}, final {res['mobilised_friction_deg'][-1]:.2f} deg, "
          f"dilatancy {res['psi_deg']:.2f} deg")
    cone = [friction_angle_triaxial(prm.alpha, b, prm.gamma, prm.m)
            for b in (prm.beta, bmax, prm.beta_res)]
    print(f"open-cone triaxial angles: beta {cone[0]:.2f}, max beta(xi) {cone[1]:.2f}, "
          f"beta_res {cone[2]:.2f} deg")
    if a.csv:
        data = np.column_stack([res["axial_strain"], res["stress_ratio"],
                                res["volumetric_strain"], res["lateral_strain"]])
        atomic_write_text(a.csv, "axial_strain,stress_ratio,volumetric_strain,lateral_strain\n"
                          + "\n".join(",".join(f"{v:.10g}" for v in row) for row in data) + "\n")
    if a.plot:
        plot_element_tests(prm, a.plot, a.strain, a.steps)
    return 0


def plot_element_tests(prm: EhlersParams, path: str, strain: float = 0.2, steps: int = 400):
    """Stress ratio and volumetric strain of both paths, and F = 0 in the deviatoric plane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .ehlers import yield_function

    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6))
    for kind, c in (("biaxial", "C0"), ("triaxial", "C1")):
        r = element_test(prm, kind, strain, steps)
        ax[0].plot(100 * r["axial_strain"], r["mobilised_friction_deg"], c,
                   label=f"{kind}: peak {r['phi_peak_deg']:.1f}°")
        ax[1].plot(100 * r["axial_strain"], 100 * r["volumetric_strain"], c,
                   label=f"{kind}: ψ = {r['psi_deg']:.1f}°")
    ax[0].set(xlabel="axial strain [%]", ylabel="mobilised friction angle [deg]")
    ax[1].set(xlabel="axial strain [%]", ylabel="volumetric strain [%] (contraction +)")
    for a_ in ax[:2]:
        a_.legend(fontsize=8)
        a_.grid(alpha=0.3)
    # deviatoric section at the mean stress -p0 (principal stresses s1, s2 = s22, s3 = s33)
    p = prm.p0
    th = np.linspace(0, 2 * np.pi, 361)
    for xi, ls, lab in ((0.0, ":", "first yield"), (beta_peak(prm)[1], "-", "peak"),
                        (1e3, "--", "residual")):
        rad = []
        for t in th:
            d = np.array([np.cos(t), np.cos(t - 2 * np.pi / 3), np.cos(t + 2 * np.pi / 3)])
            lo, hi = 0.0, 10.0 * p
            for _ in range(60):  # bisection on the radius of F = 0
                mid = 0.5 * (lo + hi)
                s = -p + mid * d
                f = yield_function([s[0], s[1], 0, 0, 0, 0], s[2], prm, xi)
                lo, hi = (mid, hi) if f < 0 else (lo, mid)
            rad.append(lo)
        rad = np.array(rad)
        ax[2].plot(rad * np.cos(th + np.pi / 2), rad * np.sin(th + np.pi / 2), "k" + ls,
                   label=lab)
    ax[2].set_aspect("equal")
    ax[2].set(title=f"F = 0, deviatoric plane, p = {p:g}", xlabel="N/mm² (σ11 axis up)")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
