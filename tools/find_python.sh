#!/usr/bin/env bash
# Print the path of a Python 3.12 interpreter, or explain what is missing (exit 1).
# The system python3 on these machines is 3.11, which cannot install dolfinx.
for cand in "${PYTHON312:-}" python3.12 "$(command -v pyenv >/dev/null && echo "$(pyenv root)/versions/3.12.1/bin/python3")" "$HOME/.pyenv/versions/3.12.1/bin/python3" python3; do
  [ -n "$cand" ] || continue
  if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null; then
    command -v "$cand"; exit 0
  fi
done
echo "error: Python 3.12 not found (dolfinx wheels need 3.12). Install it with 'pyenv install 3.12.1'" >&2
echo "       or set PYTHON312=/path/to/python3.12." >&2
exit 1
