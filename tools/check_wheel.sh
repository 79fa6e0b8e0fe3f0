#!/usr/bin/env bash
# What a user installs, tested outside the checkout: build the sdist, build the
# wheel from the sdist, install it into a fresh venv in a temp folder and run
# the commands users run (thumbnail, render --scene paper, demo), then the tests
# marked `wheel` (what the wheel changes: the commands, the package data, the import
# and the API) against the installed package. The rest of the suite tests the same
# code and ran once already (make test, make test-slow): not twice.
#
#   tools/check_wheel.sh            # install, commands, the `wheel` tests
#   tools/check_wheel.sh --no-tests # only the install and the commands
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
run_tests=1
[ "${1:-}" = "--no-tests" ] && run_tests=0
PY=${PYTHON:-python3}
BUILD_PY=${BUILD_PYTHON:-$repo/.venv/bin/python}  # has the build package (tools/setup.sh)
BUILD_UV=${BUILD_UV:-$repo/.venv/bin/uv}
shared="${KAIHARA_KF_SHARED:-$repo/../shared}"
shared="$(cd "$shared" 2>/dev/null && pwd || echo "$shared")"

work="$(mktemp -d /tmp/kaihara-wheel.XXXXXX)"
trap 'rm -rf "$work"' EXIT
echo "check_wheel: building the sdist and a wheel from it in $work"
"$BUILD_PY" -m build --sdist --outdir "$work/dist" "$repo" >"$work/build.log" 2>&1 \
  || { cat "$work/build.log"; exit 1; }
sdist="$(ls "$work"/dist/*.tar.gz)"
mkdir -p "$work/src" && tar -xzf "$sdist" -C "$work/src"
src="$(ls -d "$work"/src/*/)"
"$BUILD_PY" -m pip wheel -q --no-deps --wheel-dir "$work/dist" "$src" >"$work/wheel.log" 2>&1 \
  || { cat "$work/wheel.log"; exit 1; }
wheel="$(ls "$work"/dist/*.whl)"

echo "check_wheel: installing $(basename "$wheel")[render] into a fresh venv"
"$PY" -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q --upgrade pip 2>&1 | grep -v "is ignored" || true
"$work/venv/bin/python" -m pip install -q "$wheel[render]" 2>&1 | grep -v "is ignored" || true
# pip writes bytecode for what it installs; the interpreter's own modules too, so that
# no command of a fresh install pays for compiling at start-up.
"$work/venv/bin/python" -m compileall -q -j 0 "$work/venv/lib" >/dev/null || true

mkdir -p "$work/user" && cd "$work/user"   # a user's folder: no checkout in sight
kk="$work/venv/bin/kaihara-kf"
where="$("$work/venv/bin/python" -c 'import kaihara_kf; print(kaihara_kf.__file__)')"
case "$where" in "$work/venv/"*) ;; *) echo "check_wheel: kaihara_kf imported from $where, not the venv"; exit 1;; esac
sample="$("$work/venv/bin/python" -c 'import kaihara_kf; print(kaihara_kf.sample_path("sample_02"))')"

"$kk" --version
"$kk" thumbnail "$sample" -o thumb.png --json
"$kk" render "$sample" -o paper.png --scene paper
"$kk" demo -o demo-out --workers 1
"$work/venv/bin/python" -m kaihara_kf select "$sample" --json >select.json
"$work/venv/bin/python" - <<'PYEOF'
import json, pathlib
from PIL import Image
for name in ("thumb.png", "paper.png", "demo-out/index.html", "select.json"):
    p = pathlib.Path(name)
    assert p.is_file() and p.stat().st_size > 0, f"{name} missing"
for name in ("thumb.png", "paper.png"):
    im = Image.open(name).convert("RGB")
    colours = len(im.getcolors(maxcolors=1 << 24))
    assert colours > 50, f"{name}: {colours} colours: no figure drawn?"
    print(f"check_wheel: {name} {im.size[0]}x{im.size[1]}, {colours} colours")
assert json.loads(pathlib.Path("select.json").read_text())["keyframes"]
PYEOF

if [ "$run_tests" = 1 ]; then
  echo "check_wheel: the sdist's tests marked 'wheel' against the installed wheel (all extras)"
  # The test tools with uv (tools/setup.sh says why); the package itself went in with pip above.
  "$BUILD_UV" pip install -q --python "$work/venv/bin/python" "$wheel[all,test]"
  "$work/venv/bin/python" -m compileall -q -j 0 "$work/venv/lib" "$src/tests" >/dev/null || true
  # Run from the user folder so 'python -m kaihara_kf' in subprocesses imports the wheel, not the sdist.
  KAIHARA_KF_SHARED="$shared" KAIHARA_KF_EXPECT_INSTALLED=1 \
    "$work/venv/bin/pytest" -q -p no:cacheprovider -n "${TEST_WORKERS:-2}" --dist loadgroup -m wheel \
    "$src/tests"
fi
echo "check_wheel: ok"
