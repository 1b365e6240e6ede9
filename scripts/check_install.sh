#!/usr/bin/env bash
# The package installs anywhere: build the wheel (not editable), install it into a fresh virtual
# environment, and render and run the smoke scene from a folder outside the checkout. CI runs this
# after `make test` (the wheel's dependencies come from pip's cache, filled by `make setup`).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
PY=${PYTHON:-python3}

.venv/bin/python -m pip wheel -q --no-deps -w "$WORK/dist" . >/dev/null
"$PY" -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -q --upgrade pip >/dev/null
"$WORK/venv/bin/python" -m pip install -q "$WORK"/dist/demdeck-*.whl
if "$WORK/venv/bin/python" -c 'import demdeck, sys; sys.exit(demdeck.__file__.startswith(sys.argv[1]))' "$ROOT"; then
  :
else
  echo "check_install: the fresh venv imports demdeck from the checkout, not from the wheel" >&2; exit 1
fi
mkdir "$WORK/elsewhere"
cp studies/smoke.toml "$WORK/elsewhere/"
cd "$WORK/elsewhere"
"$WORK/venv/bin/demdeck" render smoke.toml --out rendered
"$WORK/venv/bin/demdeck" run smoke.toml --out ran --quiet
test -s rendered/in.deck && test -s ran/stress.csv
"$WORK/venv/bin/python" - <<'PY'
import json
r = json.load(open("ran/result.json"))
assert r["status"] == "completed", r
print(f"check_install: the wheel rendered and ran the smoke scene outside the checkout ({r['steps_completed']} steps)")
PY
