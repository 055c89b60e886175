#!/usr/bin/env bash
# Creates the project's virtual environment in .venv/ (idempotent): Python 3.11 with the
# pinned packages of requirements.txt. Re-runs pip only when requirements.txt changed.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/.venv"
stamp="$venv/.requirements.sha256"
want="$(cat "$root/requirements.txt" "$root/requirements-nodeps.txt" | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/python" ]; then
  exit 0
fi
py="${PYTHON:-}"
if [ -z "$py" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1; then py="$cand"; break; fi
  done
fi
[ -n "$py" ] || { echo "bootstrap-venv: no python3.11 or python3 on PATH" >&2; exit 1; }
if [ ! -x "$venv/bin/python" ]; then
  echo "bootstrap-venv: creating $venv with $("$py" --version)"
  "$py" -m venv "$venv"
fi
echo "bootstrap-venv: installing requirements.txt (torch is large; first run takes a few minutes)"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$root/requirements.txt"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps -r "$root/requirements-nodeps.txt"
echo "$want" > "$stamp"
