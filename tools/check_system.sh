#!/usr/bin/env bash
# The gmsh wheel loads these system libraries; warn (not fail) with the apt-get line if one is missing.
missing=()
for lib in libGLU.so.1:libglu1-mesa libGL.so.1:libgl1 libXrender.so.1:libxrender1 libXcursor.so.1:libxcursor1 \
           libXft.so.2:libxft2 libXinerama.so.1:libxinerama1 libfontconfig.so.1:libfontconfig1; do
  so=${lib%%:*}; pkg=${lib##*:}
  ldconfig -p 2>/dev/null | grep -q "$so" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "warning: gmsh needs system libraries that are missing: apt-get install -y ${missing[*]}" >&2
fi
exit 0
