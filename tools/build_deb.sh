#!/usr/bin/env bash
# Build the Debian packages in a clean copy of the tree and check them, leaving the system as it was.
#
#   tools/build_deb.sh [--check] [--keep DIR] [--install | --no-install] [--ref REF | --worktree] [--debs DIR]
#
#   --check       run dh_auto_test (ctest: the C++ selftests and pytest with Debian's python3);
#                 without it the build uses DEB_BUILD_OPTIONS=nocheck and the built packages are
#                 checked instead (padpose_selftest, import, padpose estimate, a find_package consumer).
#   --keep DIR    copy the .deb files and the build log to DIR
#   (default)     check the packages without installing them: their contents (dpkg-deb), that their
#                 dependencies are installed here (apt-get -s), then unpacked into a temporary root
#                 (dpkg --root) and run from there against this machine's libraries and python3
#   --install     install them into the system instead (root: apt-get install ./*.deb), check them
#                 there and purge them again at the end, also on failure
#   --no-install  only build and run lintian
#   --ref REF     build the committed tree of REF (default HEAD), via git archive
#   --worktree    build the files git tracks as they are in the working tree instead
#   --debs DIR    skip the build: check the .deb files in DIR (from --keep)
#
# The build runs with a clean environment (env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root) so
# no venv or pyenv python leaks into it. Exit code 0 only when every step passed.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
CHECK=0
KEEP=""
INSTALL=root  # root: a temporary root; system: apt-get install (--install); none: build only
WORKTREE=0
REF=HEAD
DEBS=""
while [ $# -gt 0 ]; do
  case "$1" in
    --check) CHECK=1 ;;
    --keep) KEEP="$2"; shift ;;
    --install) INSTALL=system ;;
    --no-install) INSTALL=none ;;
    --worktree) WORKTREE=1 ;;
    --ref) REF="$2"; shift ;;
    --debs) DEBS="$(cd "$2" && pwd)"; shift ;;
    -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
    *) echo "build_deb.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done

PKGS="libpadpose0 libpadpose-dev padpose-tools python3-padpose"
CLEAN_ENV=(env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 DEBIAN_FRONTEND=noninteractive)
step() { printf '\n== %s\n' "$*"; }
fail() { echo "build_deb.sh: FAIL: $*" >&2; exit 1; }

for tool in dpkg-buildpackage dh; do
  command -v "$tool" >/dev/null || fail "$tool is missing: apt-get install dpkg-dev debhelper fakeroot"
done
if [ "$INSTALL" = system ] && [ "$(id -u)" != 0 ]; then
  fail "installing the packages needs root (without --install they are checked in a temporary root)"
fi
if [ "$INSTALL" = system ]; then
  for p in $PKGS; do
    if dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      fail "$p is already installed on this machine; remove it first (this script purges what it installs)"
    fi
  done
fi

WORK="$(mktemp -d /tmp/padpose-deb.XXXXXX)"
INSTALLED=0
cleanup() {
  rc=$?
  if [ "$INSTALLED" = 1 ]; then
    step "removing the packages"
    "${CLEAN_ENV[@]}" apt-get purge -y -qq $PKGS >/dev/null || echo "build_deb.sh: could not purge $PKGS" >&2
  fi
  rm -rf "$WORK"
  exit $rc
}
trap cleanup EXIT

if [ -n "$DEBS" ]; then
  step "using the packages in $DEBS"
  cp "$DEBS"/*.deb "$DEBS"/*.changes "$DEBS"/*.buildinfo "$WORK"/ 2>/dev/null || cp "$DEBS"/*.deb "$WORK"/
  SRC="$ROOT"
  VERSION="$(dpkg-parsechangelog -l "$ROOT/debian/changelog" -S Version)"
else
# Step 1: a clean copy of the tree: the committed tree of REF (default HEAD; in CI, a fresh clone),
# or with --worktree the files git tracks as they are now in the working tree. No build dirs, no
# venv, no __pycache__, no one's uncommitted work. It is the native source padpose-<version>.
SRC="$WORK/tree"
mkdir -p "$SRC"
if [ "$WORKTREE" = 1 ]; then
  step "copying the working tree's tracked files to $SRC"
  (cd "$ROOT" && git ls-files -z --cached | xargs -0 -I{} sh -c 'test -e "{}" && printf "%s\0" "{}"' \
     | tar --null -T - -cf -) | tar -xf - -C "$SRC"
else
  step "git archive $REF to $SRC ($(git -C "$ROOT" rev-parse --short "$REF"))"
  git -C "$ROOT" archive "$REF" | tar -xf - -C "$SRC"
fi
VERSION="$(dpkg-parsechangelog -l "$SRC/debian/changelog" -S Version)"
mv "$SRC" "$WORK/padpose-$VERSION"
SRC="$WORK/padpose-$VERSION"

# Step 2: build with a clean environment.
OPTS="parallel=2"
PROFILE=()
[ "$CHECK" = 1 ] || { OPTS="$OPTS nocheck"; PROFILE=(-Pnocheck); }  # the profile drops the test-only build deps
step "dpkg-buildpackage -us -uc -b ${PROFILE[*]} (DEB_BUILD_OPTIONS=$OPTS)"
t0=$(date +%s)
(cd "$SRC" && "${CLEAN_ENV[@]}" DEB_BUILD_OPTIONS="$OPTS" dpkg-buildpackage -us -uc -b "${PROFILE[@]}") \
  >"$WORK/build.log" 2>&1 || {
    grep -B2 -A25 -E "FAILED|Error [0-9]|error:|\*\*\* .* failed" "$WORK/build.log" | head -150
    tail -40 "$WORK/build.log"
    [ -z "$KEEP" ] || { mkdir -p "$KEEP"; cp "$WORK/build.log" "$KEEP"/; }
    fail "dpkg-buildpackage failed (log above${KEEP:+; whole log in $KEEP/build.log})"; }
echo "built in $(( $(date +%s) - t0 )) s:"
if [ "$CHECK" = 1 ]; then
  grep -E "tests passed|tests failed|Test +#|passed, .* failed|skipped" "$WORK/build.log" | tail -25 || true
fi
ls -1 "$WORK"/*.deb
if [ -n "$KEEP" ]; then
  mkdir -p "$KEEP"
  cp "$WORK"/*.deb "$WORK"/*.changes "$WORK"/*.buildinfo "$WORK/build.log" "$KEEP"/
fi
fi

# Step 3: lintian: no errors allowed (warnings are printed).
if command -v lintian >/dev/null; then
  step "lintian"
  "${CLEAN_ENV[@]}" lintian --fail-on error "$WORK"/*.deb \
    || fail "lintian reports errors"
  echo "lintian: no errors"
else
  echo "(lintian not installed: skipped)"
fi

[ "$INSTALL" != none ] || { echo "build_deb.sh: built (not checked: --no-install)"; exit 0; }

DEBS_TO_CHECK=()
for p in $PKGS; do DEBS_TO_CHECK+=("$WORK/${p}_${VERSION}_"*.deb); done  # not the -dbgsym packages
MA="$(dpkg-architecture -qDEB_HOST_MULTIARCH)"

# Step 4a: what each package holds.
step "dpkg-deb --contents: each package's files"
want() {  # want PACKAGE PATH...: each PATH (a pattern) is in the package
  local deb list f
  deb="$(ls "$WORK/${1}_${VERSION}_"*.deb)"; shift
  list="$(dpkg-deb --contents "$deb" | awk '{print $6}' | sed 's,^\./,/,')"
  for f in "$@"; do
    grep -qx -- "$f" <<<"$list" || fail "$(basename "$deb") has no $f"
  done
  echo "$(basename "$deb"): the $# expected paths are there ($(wc -l <<<"$list") in all)"
}
want libpadpose0 "/usr/lib/$MA/libpadpose\.so\.0" "/usr/lib/$MA/libpadpose\.so\.0\..*"
want libpadpose-dev /usr/include/padpose/pose.hpp /usr/include/padpose/corners.hpp "/usr/lib/$MA/libpadpose.so" \
  "/usr/lib/$MA/cmake/padpose/padposeConfig.cmake" "/usr/lib/$MA/pkgconfig/padpose.pc"
want padpose-tools /usr/bin/padpose_selftest
want python3-padpose /usr/bin/padpose /usr/lib/python3/dist-packages/padpose/__init__.py \
  "/usr/lib/python3/dist-packages/padpose/_core.cpython-.*\.so" /usr/lib/python3/dist-packages/padpose/models/padpose_quadrant.onnx

if [ "$INSTALL" = system ]; then
  # Step 4b: install the packages (apt pulls their dependencies).
  step "apt-get install ./<package>_${VERSION}_*.deb"
  INSTALLED=1
  (cd "$WORK" && "${CLEAN_ENV[@]}" apt-get install -y -qq --no-install-recommends "${DEBS_TO_CHECK[@]}" >"$WORK/install.log" 2>&1) \
    || { tail -30 "$WORK/install.log"; fail "apt-get install failed"; }
  dpkg-query -W $PKGS
  R=""
  RUN_ENV=("${CLEAN_ENV[@]}")
else
  # Step 4b: their dependencies are installed on this machine (a simulated install pulls in nothing else),
  # so that the unpacked packages run here as they would when installed.
  step "apt-get install -s ./<package>_${VERSION}_*.deb (dependencies)"
  "${CLEAN_ENV[@]}" apt-get install -s --no-install-recommends "${DEBS_TO_CHECK[@]}" >"$WORK/simulate.log" 2>&1 \
    || { tail -20 "$WORK/simulate.log"; fail "the packages' dependencies cannot be installed here"; }
  extra="$(awk '$1 == "Inst" {print $2}' "$WORK/simulate.log" | grep -vxF -f <(tr ' ' '\n' <<<"$PKGS") | xargs || true)"
  [ -z "$extra" ] || fail "the packages' dependencies are not installed here: apt-get install $extra (or use --install)"
  echo "every dependency is installed ($(awk '$1 == "Inst"' "$WORK/simulate.log" | wc -l) packages would be installed: padpose's own)"
  # Step 4c: unpack into a temporary root with its own (empty) dpkg database: nothing outside $WORK changes.
  R="$WORK/root"
  step "dpkg --root $R --unpack"
  mkdir -p "$R/var/lib/dpkg/info" "$R/var/lib/dpkg/updates" "$R/var/lib/dpkg/triggers"
  : > "$R/var/lib/dpkg/status"
  "${CLEAN_ENV[@]}" dpkg --root="$R" --log="$WORK/dpkg.log" --force-not-root --no-triggers --unpack "${DEBS_TO_CHECK[@]}" >"$WORK/unpack.log" 2>&1 \
    || { cat "$WORK/unpack.log"; fail "dpkg --root --unpack failed"; }
  dpkg-query --root="$R" -W -f='${Package} ${Version} ${Status}\n' $PKGS
  RUN_ENV=("${CLEAN_ENV[@]}" PATH="$R/usr/bin:/usr/sbin:/usr/bin:/sbin:/bin" LD_LIBRARY_PATH="$R/usr/lib/$MA"
           PYTHONPATH="$R/usr/lib/python3/dist-packages" CMAKE_PREFIX_PATH="$R/usr"
           PKG_CONFIG_PATH="$R/usr/lib/$MA/pkgconfig" PKG_CONFIG_SYSROOT_DIR="$R")
fi

# Step 5: the packages work, from a directory outside the tree (installed, or from the temporary root R).
# Every check runs; the script fails at the end if any failed.
FAILED=()
bad() { echo "build_deb.sh: FAIL: $*" >&2; FAILED+=("$*"); }
RUN="$WORK/run"; mkdir -p "$RUN"; cd "$RUN"
step "padpose_selftest"
if "${RUN_ENV[@]}" "$R/usr/bin/padpose_selftest" >selftest.log 2>&1; then tail -1 selftest.log
else grep -E "^FAIL" selftest.log || true; tail -1 selftest.log; bad "padpose_selftest"; fi
step "import padpose"
"${RUN_ENV[@]}" PADPOSE_ROOT="$R" /usr/bin/python3 -c 'import os, padpose, sys; r = os.environ["PADPOSE_ROOT"]; f = padpose.__file__; print("padpose", padpose.__version__, "from", "(root)" + f[len(r):] if r and f.startswith(r) else f); sys.exit(0 if f.startswith(r + "/usr/lib/python3/dist-packages/") else 1)' \
  || bad "padpose is not imported from the package"

step "padpose estimate on a rendered image with --bbox (debian/tests/estimate)"
mkdir -p estimate
"${RUN_ENV[@]}" AUTOPKGTEST_TMP="$RUN/estimate" sh "$SRC/debian/tests/estimate" \
  || bad "padpose estimate did not recover the rendered pose"

step "libpadpose-dev: find_package(padpose) and pkg-config"
mkdir -p consumer && cd consumer
cat > CMakeLists.txt <<'EOF'
cmake_minimum_required(VERSION 3.18)
project(consumer CXX)
find_package(padpose REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE padpose::padpose)
EOF
cat > main.cpp <<'EOF'
#include <padpose/version.hpp>
#include <iostream>
int main() { std::cout << "padpose " << padpose::version() << "\n"; return padpose::version().empty(); }
EOF
if "${RUN_ENV[@]}" cmake -S . -B b -DCMAKE_BUILD_TYPE=Release >cmake.log 2>&1 \
   && "${RUN_ENV[@]}" cmake --build b >>cmake.log 2>&1; then
  grep -q "padpose_DIR:PATH=$R/usr/lib/$MA/cmake/padpose" b/CMakeCache.txt || bad "find_package(padpose) found another padpose"
  "${RUN_ENV[@]}" ./b/consumer || bad "the find_package(padpose) consumer does not run"
else
  cat cmake.log; bad "find_package(padpose) consumer does not configure or build"
fi
if "${RUN_ENV[@]}" g++ -std=c++17 main.cpp -o pc_consumer $("${RUN_ENV[@]}" pkg-config --cflags --libs padpose); then
  "${RUN_ENV[@]}" ./pc_consumer || bad "the pkg-config consumer does not run"
else
  bad "pkg-config padpose does not build a consumer"
fi
cd "$RUN"

echo
if [ ${#FAILED[@]} -gt 0 ]; then
  echo "build_deb.sh: ${#FAILED[@]} check(s) failed:"; printf '  %s\n' "${FAILED[@]}"
  exit 1
fi
if [ "$INSTALL" = system ]; then
  echo "build_deb.sh: OK ($PKGS built, installed, checked; purged at exit)"
else
  echo "build_deb.sh: OK ($PKGS built, checked in a temporary root; nothing installed)"
fi
