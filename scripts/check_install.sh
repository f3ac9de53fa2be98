#!/usr/bin/env bash
# The user's install path, end to end (`make check-install`; CI runs it after `make test`):
#   1. build the sdist and, from it, the wheel (`python -m build`);
#   2. install the wheel into a throwaway venv outside the checkout (versions constrained by
#      requirements.lock, so they match CI's and pip's cache serves them);
#   3. from an empty folder: import, `demo --quick`, `example`, `simulate` + `fit`,
#      `cache info` and `cache clear`, with the user cache in a temporary folder;
#   4. check that no file or folder inside the installed package was created, changed or
#      removed (file list and SHA-256 before and after: CI runs as root, so a read-only
#      install would prove nothing), that nothing was created elsewhere in site-packages,
#      and that the cache went where it should.
# Any failure exits non-zero with a line saying what failed.
#
# Environment: PYTHON (the interpreter of the throwaway venv; default: scripts/find-python.sh),
# BUILD_PYTHON (the one that builds; default: .venv/bin/python, which has `build`),
# KEEP=1 keeps the temporary folder for inspection.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
fail() {
    echo "check-install: FAILED: $*" >&2
    exit 1
}
say() { echo "check-install: $*" >&2; }

BUILD_PYTHON=${BUILD_PYTHON:-$ROOT/.venv/bin/python}
PYTHON=${PYTHON:-$(sh "$ROOT/scripts/find-python.sh")} || fail "no Python >= 3.12 found"
[ -x "$BUILD_PYTHON" ] || fail "$BUILD_PYTHON not found (run make test first, or set BUILD_PYTHON)"

WORK=$(mktemp -d "${TMPDIR:-/tmp}/bayes_modirl-install.XXXXXX")
case "$WORK" in "$ROOT"/*) fail "temporary folder $WORK is inside the checkout" ;; esac
if [ "${KEEP:-0}" = 1 ]; then
    say "keeping $WORK"
else
    trap 'rm -rf "$WORK"' EXIT
fi
START=$SECONDS

# -- 1. build ------------------------------------------------------------------------------
say "building sdist and wheel ..."
"$BUILD_PYTHON" -m build --no-isolation --outdir "$WORK/dist" "$ROOT" >"$WORK/build.log" 2>&1 ||
    { tail -n 40 "$WORK/build.log" >&2; fail "python -m build"; }
shopt -s nullglob
wheels=("$WORK"/dist/bayes_modirl-*.whl)
[ ${#wheels[@]} -eq 1 ] || fail "expected one wheel in $WORK/dist, found ${#wheels[@]}"
WHEEL=${wheels[0]}
say "built $(basename "$WHEEL") ($((SECONDS - START)) s)"

# -- 2. install into a fresh venv ----------------------------------------------------------
"$PYTHON" -m venv "$WORK/venv" || fail "python -m venv with $PYTHON"
VPY=$WORK/venv/bin/python
"$VPY" -m pip install --disable-pip-version-check -c "$ROOT/requirements.lock" "$WHEEL" \
    >"$WORK/pip.log" 2>&1 || { tail -n 40 "$WORK/pip.log" >&2; fail "pip install of the wheel"; }
"$VPY" -m pip check || fail "pip check in the fresh venv"
say "installed with $("$VPY" -V) ($((SECONDS - START)) s)"

SITE=$("$VPY" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
PKG=$SITE/bayes_modirl
[ -d "$PKG" ] || fail "$PKG: the package is not installed there"

# One line per file or folder of site-packages: inside the package its SHA-256 (any change
# shows), elsewhere only its path (a file created next to the package shows too).
snapshot() {
    "$VPY" - "$SITE" <<'EOF'
import hashlib
import os
import sys

site = sys.argv[1]
for folder, dirs, files in sorted(os.walk(site)):
    dirs.sort()
    rel = os.path.relpath(folder, site)
    ours = rel == "bayes_modirl" or rel.startswith("bayes_modirl" + os.sep)
    print("dir", rel)
    for name in sorted(files):
        path = os.path.join(folder, name)
        if not ours:
            print("entry", os.path.join(rel, name))
        elif os.path.islink(path):
            print("link", os.readlink(path), os.path.join(rel, name))
        else:
            with open(path, "rb") as fh:
                digest = hashlib.sha256(fh.read()).hexdigest()
            print("file", digest, os.path.join(rel, name))
EOF
}
snapshot >"$WORK/before.txt" || fail "listing $PKG"
grep -q " bayes_modirl/data/example/layout.csv$" "$WORK/before.txt" ||
    fail "the wheel lacks bayes_modirl/data/example/"

# -- 3. run the user's commands from an empty folder -----------------------------------------
RUN=$WORK/run
CACHE_HOME=$WORK/cache-home
mkdir "$RUN"
# The default user cache folder (platformdirs honours XDG_CACHE_HOME on Linux), not the
# checkout's or the caller's; nothing of the checkout on the path.
run() {
    (cd "$RUN" && env -u BAYES_MODIRL_CACHE -u PYTHONPATH XDG_CACHE_HOME="$CACHE_HOME" \
        JAX_PLATFORMS=cpu MPLBACKEND=Agg "$WORK/venv/bin/bayes-modirl" "$@") \
        >"$WORK/last.log" 2>&1 || { tail -n 40 "$WORK/last.log" >&2; fail "bayes-modirl $*"; }
}

(cd "$RUN" && "$VPY" -c '
import sys, bayes_modirl as bm
assert bm.__file__.startswith(sys.argv[1]), bm.__file__
assert (bm.EXAMPLE_DIR / "trajectories.csv").is_file(), bm.EXAMPLE_DIR
print("bayes_modirl", bm.__version__, "from", bm.__file__)
' "$PKG") || fail "import from the installed package"

t=$SECONDS
run demo --quick --out report
for f in fit.nc fit.json summary.csv steps.csv forest.png; do
    [ -s "$RUN/report/$f" ] || fail "demo --quick wrote no report/$f"
done
say "demo --quick: report/ written ($((SECONDS - t)) s)"

t=$SECONDS
run example --out example
diff -r "$RUN/example" "$PKG/data/example" >&2 || fail "example --out differs from the bundled copy"
run simulate --weights 0.5,0.3,0.2 --trials 1 --steps 200 --seed 1 --out sim
run fit sim/steps.csv --draws 100 --warmup 100 --chains 2 --seed 1 --out fit
for f in fit.nc summary.csv; do
    [ -s "$RUN/fit/$f" ] || fail "fit wrote no fit/$f"
done
say "example, simulate, fit: done ($((SECONDS - t)) s)"

# -- 4. checks -------------------------------------------------------------------------------
snapshot >"$WORK/after.txt" || fail "listing $PKG"
if ! diff -u "$WORK/before.txt" "$WORK/after.txt" >"$WORK/package.diff"; then
    cat "$WORK/package.diff" >&2
    fail "files in site-packages (or inside the installed package) were created, changed or removed"
fi
say "installed package unchanged ($(grep -c '^file' "$WORK/after.txt") files hashed," \
    "$(grep -c '^entry' "$WORK/after.txt") other files of site-packages listed)"

extra=$(cd "$RUN" && ls -A | grep -vxE 'report|example|sim|fit' || true)
[ -z "$extra" ] || fail "unexpected files in the working folder: $extra"

CACHE=$CACHE_HOME/bayes_modirl
ls "$CACHE"/qtables/qtables-*.npz >/dev/null 2>&1 || fail "no Q-tables cached in $CACHE/qtables"
[ -n "$(ls -A "$CACHE/jax" 2>/dev/null)" ] || fail "no compiled programs cached in $CACHE/jax"
run cache info
grep -q "$CACHE" "$WORK/last.log" || fail "cache info does not name $CACHE"
run cache clear
[ ! -e "$CACHE" ] || fail "cache clear left $(find "$CACHE" | head -n 5)"
say "cache in $CACHE, cleared by cache clear"

say "OK ($((SECONDS - START)) s in all)"
