# Sourced by the other scripts: make sure ./.venv exists and has jaxgen installed with the
# requested extras (e.g. EXTRAS=dev,bench). Needs only python3 (>= 3.10) on the machine.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${JAXGEN_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
  echo "jaxgen: creating virtual environment in $VENV" >&2
  "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
fi
STAMP="$VENV/.jaxgen-installed-${EXTRAS:-none}"
if [ ! -f "$STAMP" ] || [ "$ROOT/pyproject.toml" -nt "$STAMP" ]; then
  echo "jaxgen: installing jaxgen${EXTRAS:+[$EXTRAS]} into $VENV" >&2
  # The build backend's deprecation warnings say nothing about jaxgen; keep the output short.
  PYTHONWARNINGS=ignore "$VENV/bin/python" -m pip install -q -e "$ROOT${EXTRAS:+[$EXTRAS]}"
  touch "$STAMP"
fi
