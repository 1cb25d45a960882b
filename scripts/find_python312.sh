#!/usr/bin/env bash
# Print the path of a Python 3.12 interpreter, or explain what to install and fail.
# Order: $PYTHON, python3.12 on PATH (pyenv shims need PYENV_VERSION), pyenv's versions.
set -u
is312() { "$1" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 12) else 1)' 2>/dev/null; }
for cand in "${PYTHON:-}" python3.12; do
  [ -n "$cand" ] && command -v "$cand" >/dev/null 2>&1 && is312 "$cand" && { command -v "$cand"; exit 0; }
done
root=$(pyenv root 2>/dev/null || echo "$HOME/.pyenv")
for cand in $(ls -d "$root"/versions/3.12.*/bin/python3.12 2>/dev/null | sort -V -r); do
  is312 "$cand" && { echo "$cand"; exit 0; }
done
for cand in /usr/bin/python3.12 /usr/local/bin/python3.12; do
  [ -x "$cand" ] && is312 "$cand" && { echo "$cand"; exit 0; }
done
echo "error: Python 3.12 not found (lerobot 0.6.1 needs it). Install it, e.g. 'pyenv install 3.12'," >&2
echo "       or point PYTHON=/path/to/python3.12 at one." >&2
exit 1
