#!/usr/bin/env bash
# The dependency ranges in pyproject.toml, tested at both ends (make deps-check; CI runs it).
#
# Builds the sdist and the wheel from it once (as tools/check_wheel.sh does; the tests
# run are the sdist's, so editing the checkout meanwhile changes nothing), then installs
# the wheel with every extra into two fresh venvs: once
# with the newest versions the ranges allow, once with each direct dependency at its
# lower bound (tools/lowest_constraints.py writes them as constraints: uv's
# --resolution lowest-direct). In each: the commands users run, then the tests that
# exercise the installed package against its dependencies (import and API, package
# data, image output, rendering, the HTTP service, the notebook). uv's cache is kept
# between runs, so a second run downloads nothing.
#
#   tools/check_deps.sh            # both ends
#   tools/check_deps.sh lowest     # one end: newest | lowest
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
ends="${*:-newest lowest}"
PY=${PYTHON:-python3}
BUILD_PY=${BUILD_PYTHON:-$repo/.venv/bin/python}
BUILD_UV=${BUILD_UV:-$repo/.venv/bin/uv}  # resolves in seconds where pip backtracks (tools/setup.sh)
shared="${KAIHARA_KF_SHARED:-$repo/../shared}"
shared="$(cd "$shared" 2>/dev/null && pwd || echo "$shared")"
# The wheel-level tests: what depends on the installed dependencies, not the whole suite.
DEPS_TESTS=${DEPS_TESTS:-"test_package.py test_outputs.py test_repr.py test_rendering.py test_service.py test_notebook.py"}

work="$(mktemp -d /tmp/kaihara-deps.XXXXXX)"
trap 'rm -rf "$work"' EXIT

echo "check_deps: building the sdist and the wheel from it"
"$BUILD_PY" -m build --sdist --outdir "$work/dist" "$repo" >"$work/build.log" 2>&1 || { cat "$work/build.log"; exit 1; }
mkdir -p "$work/src" && tar -xzf "$(ls "$work"/dist/*.tar.gz)" -C "$work/src"
src="$(ls -d "$work"/src/*/)"
"$BUILD_PY" -m pip wheel -q --no-deps --wheel-dir "$work/dist" "$src" >"$work/wheel.log" 2>&1 \
  || { cat "$work/wheel.log"; exit 1; }
wheel="$(ls "$work"/dist/*.whl)"
"$BUILD_PY" "$src/tools/lowest_constraints.py" all test >"$work/lowest.txt"

for end in $ends; do
  venv="$work/$end"
  "$PY" -m venv "$venv"
  case "$end" in
    newest) constraints=() ;;
    lowest) constraints=(-c "$work/lowest.txt") ;;
    *) echo "check_deps: unknown end '$end' (newest or lowest)"; exit 2 ;;
  esac
  echo "check_deps: $end: installing $(basename "$wheel")[all,test]"
  "$BUILD_UV" pip install -q --python "$venv/bin/python" "${constraints[@]}" "$wheel[all,test]"
  "$BUILD_UV" pip check --python "$venv/bin/python"
  "$venv/bin/python" -m pip list --format=freeze 2>/dev/null | grep -iE \
    "^(numpy|trimesh|pyrender2|pyopengl|pillow|jinja2|dask|distributed|tqdm|fastapi|starlette|uvicorn|python-multipart|fastapi-offline|prometheus-client)==" \
    | tr '\n' ' ' | sed "s/^/check_deps: $end: /"; echo

  user="$work/$end-user"; mkdir -p "$user"
  (
    cd "$user"   # no checkout in sight: the installed package only
    kk="$venv/bin/kaihara-kf"
    sample="$("$venv/bin/python" -c 'import kaihara_kf; print(kaihara_kf.sample_path("sample_02"))')"
    "$kk" --version
    "$kk" thumbnail "$sample" -o thumb.webp
    "$kk" render "$sample" -o paper.jpg --scene paper
    "$kk" demo -o demo-out --workers 1 --quiet >/dev/null
    "$venv/bin/python" -m kaihara_kf select "$sample" --json >select.json
    "$venv/bin/python" - <<'PYEOF'
import json, pathlib
from PIL import Image
for name, fmt in (("thumb.webp", "WEBP"), ("paper.jpg", "JPEG")):
    im = Image.open(name)
    assert im.format == fmt, (name, im.format)
    colours = len(im.convert("RGB").getcolors(maxcolors=1 << 24))
    assert colours > 50, f"{name}: {colours} colours: no figure drawn?"
assert pathlib.Path("demo-out/index.html").stat().st_size > 0
assert json.loads(pathlib.Path("select.json").read_text())["keyframes"]
PYEOF
    tests=()
    for t in $DEPS_TESTS; do tests+=("$src/tests/$t"); done
    KAIHARA_KF_SHARED="$shared" KAIHARA_KF_EXPECT_INSTALLED=1 \
      "$venv/bin/python" -m pytest -q -p no:cacheprovider -n "${TEST_WORKERS:-2}" --dist loadgroup "${tests[@]}"
  )
  echo "check_deps: $end: ok"
done
echo "check_deps: ok ($ends)"
