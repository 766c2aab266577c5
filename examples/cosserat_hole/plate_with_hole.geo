// Quarter of a plate [0, R]^2 with a hole of radius a at the origin, for
//   gmsh -2 plate_with_hole.geo -o plate_with_hole.msh
// The physical-group NAMES are what micropolar_fem reads (docs/micropolar_fem.md, "Mesh
// problems"): symmetry_x / symmetry_y are mirror planes (normal displacement 0, phi = 0),
// traction carries bc.traction; unnamed or other names (free) stay traction-free.
a = 1.0;        // hole radius, mm
R = 20.0;       // plate half-width, mm (finite-plate error of the SCF ~ 0.3 %)
h_hole = 0.1;   // element size at the hole edge, mm
h_far = 2.0;    // element size far from it, mm

Point(1) = {0, 0, 0};
Point(2) = {a, 0, 0};
Point(3) = {R, 0, 0};
Point(4) = {R, R, 0};
Point(5) = {0, R, 0};
Point(6) = {0, a, 0};
Line(1) = {2, 3};          // y = 0
Line(2) = {3, 4};          // x = R
Line(3) = {4, 5};          // y = R
Line(4) = {5, 6};          // x = 0
Circle(5) = {6, 1, 2};     // the hole
Curve Loop(1) = {1, 2, 3, 4, 5};
Plane Surface(1) = {1};

Physical Curve("symmetry_y") = {1};
Physical Curve("traction") = {2};
Physical Curve("free") = {3, 5};
Physical Curve("symmetry_x") = {4};
Physical Surface("plate") = {1};

// graded: h_hole at the hole, growing by half of it per hole radius, at most h_far
Field[1] = Distance;
Field[1].CurvesList = {5};
Field[1].Sampling = 200;
Field[2] = MathEval;
Field[2].F = Sprintf("Min(%g * (1 + 0.5 * F1 / %g), %g)", h_hole, a, h_far);
Background Field = 2;
Mesh.MeshSizeExtendFromBoundary = 0;
Mesh.MeshSizeFromPoints = 0;
Mesh.MeshSizeFromCurvature = 0;
Mesh.Algorithm = 6;
