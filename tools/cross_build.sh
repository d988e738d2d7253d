#!/usr/bin/env bash
# Cross-build the Debian packages for the Raspberry Pi's architectures and test them under qemu.
#
#   tools/cross_build.sh [ARCH...] [--cache DIR | --no-cache] [--refresh-cache] [--work DIR]
#                        [--keep DIR] [--ref REF | --worktree]
#
#   ARCH             arm64 (64-bit Raspberry Pi OS: Pi 3, 4, 5, 400, 500, Zero 2 W, CM3/4/5) and/or
#                    armhf (32-bit Raspberry Pi OS, ARMv7: Pi 2, 3, 4, 5, 400, Zero 2 W; not the
#                    ARMv6 Pi 1 / Zero / Zero W); default: both. (--arch ARCH also works.)
#   --cache DIR      where the prepared chroots are cached as DIR/bookworm-<arch>-<key>.tar.zst
#                    (default ${XDG_CACHE_HOME:-$HOME/.cache}/padpose-cross); <key> hashes the package
#                    lists (this script's and debian/control's Build-Depends), so a change makes a new one
#   --no-cache       neither read nor write the cache (everything from the mirror)
#   --refresh-cache  make the chroots from the mirror and replace the cached ones
#   --work DIR       scratch space and logs (default /var/tmp/padpose-cross); the chroots made there
#                    are removed at the end, the logs stay in DIR/logs/
#   --keep DIR       copy the cross-built .deb files to DIR/<arch>/
#   --ref REF        the commit to build (default HEAD), taken with git archive
#   --worktree       build the files git tracks as they are in the working tree instead
#
# For each architecture:
#   1. a bookworm chroot (amd64 build machine + the target as a foreign architecture; a chroot
#      because the host's amd64 -dev packages, libopencv-dev among them, cannot co-install with the
#      target's, nor arm64's with armhf's): from the cache when it holds one for the same package
#      lists (no network needed then), otherwise one mmdebstrap --variant=buildd
#      --architectures=amd64,arm64,armhf run makes the common base for all the architectures asked for,
#      each copy gets crossbuild-essential-<arch> and `apt-get build-dep -a <arch> -Pcross,nocheck .`
#      plus the target's python3 .debs for step 3, and is saved to the cache;
#   2. dpkg-buildpackage -a <arch> -Pcross,nocheck -us -uc -b on a clean copy of the tree (the tests
#      cannot run on the build machine: they run once, in step 3);
#   3. the tests: the <arch> padpose_selftest under qemu-<cpu>-static inside the chroot (the chroot is
#      its library root), and python3-padpose:<arch> imported (and one pose solved) by the target's own
#      python3.11 under qemu, unpacked beside the chroot's amd64 python (the two cannot co-install).
# Needs root, mmdebstrap, qemu-user-static, zstd, and a Debian mirror (deb.debian.org, or
# $PADPOSE_MIRROR) unless the cache holds the chroots. Exit code 0 only when every step of every
# architecture passed; the last lines say which step failed and where its log is.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ARCHES=()
CACHE="${XDG_CACHE_HOME:-${HOME:-/root}/.cache}/padpose-cross"
USE_CACHE=1
REFRESH=0
WORK=/var/tmp/padpose-cross
KEEP=""
REF=HEAD
WORKTREE=0
MIRROR="${PADPOSE_MIRROR:-http://deb.debian.org/debian}"
SUITE=bookworm
while [ $# -gt 0 ]; do
  case "$1" in
    arm64|armhf) ARCHES+=("$1") ;;
    --arch) ARCHES+=("$2"); shift ;;
    --cache) CACHE="$2"; shift ;;
    --no-cache) USE_CACHE=0 ;;
    --refresh-cache) REFRESH=1 ;;
    --work) WORK="$2"; shift ;;
    --keep) KEEP="$2"; shift ;;
    --ref) REF="$2"; shift ;;
    --worktree) WORKTREE=1 ;;
    -h|--help) sed -n '2,36p' "$0"; exit 0 ;;
    *) echo "cross_build.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done
[ ${#ARCHES[@]} -gt 0 ] || ARCHES=(arm64 armhf)

T_START=$(date +%s)
ARCH=-
STAGE=setup
SUMMARY=()
FAILED=()
step() { printf '\n== [%s] %s\n' "$ARCH" "$*"; }
fail() {  # a step that the rest depends on failed: stop here
  echo "cross_build.sh: FAIL [$ARCH] $STAGE: $*" >&2
  exit 1
}
bad() { echo "cross_build.sh: FAIL [$ARCH] $*" >&2; FAILED+=("[$ARCH] $*"); }  # a test failed: go on
# run a logged command; on failure print its log's tail and fail with the log's path.
logged() {
  local log="$1"; shift
  "$@" >"$log" 2>&1 || { echo "--- last lines of $log:" >&2; tail -30 "$log" >&2; fail "see $log"; }
}

[ "$(id -u)" = 0 ] || fail "needs root (mmdebstrap, chroot, mount)"
for t in mmdebstrap zstd git dpkg-parsechangelog; do
  command -v "$t" >/dev/null || fail "$t is missing: apt-get install mmdebstrap zstd git dpkg-dev qemu-user-static"
done
for a in "${ARCHES[@]}"; do
  case "$a" in arm64|armhf) ;; *) fail "unknown architecture '$a' (arm64 or armhf)" ;; esac
done

CLEAN_ENV=(env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 DEBIAN_FRONTEND=noninteractive)
VERSION="$(dpkg-parsechangelog -l "$ROOT/debian/changelog" -S Version)"

# What goes into the chroots. The base: the build machine's side, common to every target.
BASE_PKGS="debhelper dh-python cmake pybind11-dev python3-dev libeigen3-dev file"
# The target's python3.11 with numpy and yaml (step 3), as .debs kept in the chroot's /opt/pydebs.
PYPKGS="python3.11-minimal libpython3.11-minimal libpython3.11-stdlib python3-numpy python3-yaml libyaml-0-2
        libblas3 liblapack3 libgfortran5 libexpat1 zlib1g libffi8 libbz2-1.0 liblzma5"
CACHE_FORMAT=2  # bump when the way a chroot is prepared changes
KEY="$( { echo "$CACHE_FORMAT $SUITE $BASE_PKGS $PYPKGS"
          sed -n '/^Build-Depends:/,/^[A-Z][A-Za-z-]*:/p' "$ROOT/debian/control" | sed '$d'; } \
        | sha256sum | cut -c1-12)"

mkdir -p "$WORK/logs"
LOGS="$WORK/logs"
MOUNTED=()
CHROOTS=()
CH=""
in_chroot() { chroot "$CH" "${CLEAN_ENV[@]}" "$@"; }
mount_chroot() {  # $1: chroot; /proc and /dev for apt, dpkg and the build
  local m
  for m in proc dev; do
    if ! mountpoint -q "$1/$m"; then mount --rbind "/$m" "$1/$m"; mount --make-rslave "$1/$m"; MOUNTED+=("$1/$m"); fi
  done
  cp -L /etc/resolv.conf "$1/etc/resolv.conf" 2>/dev/null || true
}
umount_chroot() {
  local m
  for m in dev proc; do if mountpoint -q "$1/$m"; then umount -R "$1/$m" || umount -l "$1/$m"; fi; done
}
# A finished chroot (2-3 GB, ~100k files) is removed in the background: deleting it took minutes on a
# busy machine. Leftovers of a run that was killed (DIR/*-<pid> of a pid no longer running) go the same way.
discard() {
  local d="$1"
  [ -e "$d" ] || return 0
  umount_chroot "$d" 2>/dev/null || true
  if grep -q " $d/" /proc/mounts; then echo "cross_build.sh: left $d (still mounted)" >&2; return 0; fi
  case "$d" in *.removing) ;; *) mv "$d" "$d.removing" && d="$d.removing" ;; esac
  (ionice -c3 nice rm -rf "$d" >/dev/null 2>&1 &)
}
cleanup() {
  rc=$?
  set +e
  for ((i = ${#MOUNTED[@]} - 1; i >= 0; i--)); do
    mountpoint -q "${MOUNTED[$i]}" && { umount -R "${MOUNTED[$i]}" 2>/dev/null || umount -l "${MOUNTED[$i]}"; }
  done
  for c in "${CHROOTS[@]}"; do discard "$c"; done
  if [ ${#SUMMARY[@]} -gt 0 ]; then echo; echo "summary:"; printf '  %s\n' "${SUMMARY[@]}"; fi
  echo "total $(( $(date +%s) - T_START )) s; logs in $LOGS"
  exit $rc
}
trap cleanup EXIT
trap 'exit 130' INT TERM

for d in "$WORK"/*-[0-9]*; do
  [ -d "$d" ] || continue
  pid="${d##*-}"; pid="${pid%.removing}"
  kill -0 "$pid" 2>/dev/null || discard "$d"
done

# The clean copy of the tree, once, as a tar stream file.
STAGE="source"
SRC_TAR="$WORK/source.tar"
if [ "$WORKTREE" = 1 ]; then
  (cd "$ROOT" && git ls-files -z --cached | while IFS= read -r -d '' f; do [ -e "$f" ] && printf '%s\0' "$f"; done \
     | tar --null -T - -cf "$SRC_TAR")
  SRC_DESC="the working tree's tracked files"
else
  git -C "$ROOT" archive -o "$SRC_TAR" "$REF"
  SRC_DESC="git archive $REF ($(git -C "$ROOT" rev-parse --short "$REF"))"
fi

# Step 1a: the common base, made by mmdebstrap only when some architecture is not in the cache.
BASE=""
make_base() {
  [ -z "$BASE" ] || return 0
  BASE="$WORK/base-$$"
  CHROOTS+=("$BASE")
  step "mmdebstrap --variant=buildd --architectures=amd64,arm64,armhf $SUITE (base for every target)"
  local t0; t0=$(date +%s)
  rm -rf "$BASE"
  logged "$LOGS/mmdebstrap.log" mmdebstrap --variant=buildd --architectures=amd64,arm64,armhf \
    --include="$(echo $BASE_PKGS | tr ' ' ,)" \
    --aptopt='Acquire::Retries "3"' --aptopt='APT::Install-Recommends "false"' \
    --skip=cleanup/apt/lists "$SUITE" "$BASE" "$MIRROR"
  echo "base made in $(( $(date +%s) - t0 )) s"
  SUMMARY+=("base: mmdebstrap $(( $(date +%s) - t0 )) s")
}

for ARCH in "${ARCHES[@]}"; do
  case "$ARCH" in
    arm64) CPU=aarch64; TRIPLET=aarch64-linux-gnu ;;
    armhf) CPU=arm; TRIPLET=arm-linux-gnueabihf ;;
  esac
  STAGE=setup
  QEMU="$(command -v qemu-$CPU-static || true)"
  [ -n "$QEMU" ] || fail "qemu-$CPU-static is missing: apt-get install qemu-user-static"
  t_arch=$(date +%s)
  CH="$WORK/$SUITE-$ARCH-$$"
  CHROOTS+=("$CH")
  TARBALL="$CACHE/$SUITE-$ARCH-$KEY.tar.zst"

  # Step 1: the chroot with the target's build dependencies.
  STAGE="chroot"
  t0=$(date +%s)
  if [ "$USE_CACHE" = 1 ] && [ "$REFRESH" = 0 ] && [ -s "$TARBALL" ]; then
    step "chroot from the cache: $TARBALL"
    mkdir -p "$CH"
    tar --zstd -xpf "$TARBALL" -C "$CH" >"$LOGS/untar-$ARCH.log" 2>&1 || { tail -5 "$LOGS/untar-$ARCH.log" >&2
      fail "the cached chroot $TARBALL does not unpack: delete it or run with --refresh-cache"; }
    how="from the cache"
  else
    make_base
    step "copy of the base + crossbuild-essential-$ARCH + apt-get build-dep -a $ARCH -Pcross,nocheck ."
    # (a throw-away chroot: dpkg need not fsync, and no man-db index is wanted)
    cp -a "$BASE" "$CH"
    mount_chroot "$CH"
    mkdir -p "$CH/tmp/control/debian"
    cp "$ROOT/debian/control" "$CH/tmp/control/debian/"
    t1=$(date +%s)
    logged "$LOGS/build-dep-$ARCH.log" in_chroot sh -c "set -e
        rm -f /var/lib/man-db/auto-update
        apt-get install -y -q --no-install-recommends -o DPkg::Options::=--force-unsafe-io crossbuild-essential-$ARCH
        cd /tmp/control && apt-get build-dep -y -q --no-install-recommends -o DPkg::Options::=--force-unsafe-io \
          -a $ARCH -Pcross,nocheck .
        mkdir -p /opt/pydebs && cd /opt/pydebs && chown _apt . && \
          apt-get download -q $(for p in $PYPKGS; do printf '%s:%s ' "$p" "$ARCH"; done)
        apt-get clean"
    rm -rf "$CH/tmp/control"
    cp "$QEMU" "$CH/usr/local/bin/"
    umount_chroot "$CH"
    t_dep=$(( $(date +%s) - t1 ))
    echo "build dependencies installed in $t_dep s ($(grep -Eo '[0-9]+ newly installed' "$LOGS/build-dep-$ARCH.log" | tail -1) packages)"
    how="from the mirror: build-dep $t_dep s"
    if [ "$USE_CACHE" = 1 ]; then
      step "saving the chroot to $TARBALL"
      t1=$(date +%s)
      mkdir -p "$CACHE"
      logged "$LOGS/tar-$ARCH.log" tar --use-compress-program="zstd -T2 -3" --one-file-system -cpf "$TARBALL.tmp$$" -C "$CH" .
      mv "$TARBALL.tmp$$" "$TARBALL"
      echo "saved ($(du -h "$TARBALL" | cut -f1)) in $(( $(date +%s) - t1 )) s"
      how="$how, saved to the cache in $(( $(date +%s) - t1 )) s"
    fi
  fi
  t_chroot=$(( $(date +%s) - t0 ))
  echo "chroot ready in $t_chroot s ($how)"
  mount_chroot "$CH"

  # Step 2: the cross build on a clean copy of the tree, without the tests (they run in step 3).
  STAGE="cross build"
  step "$SRC_DESC to /build/padpose-$VERSION; dpkg-buildpackage -a $ARCH -Pcross,nocheck -us -uc -b"
  mkdir -p "$CH/build/padpose-$VERSION"
  tar -xf "$SRC_TAR" -C "$CH/build/padpose-$VERSION"
  t0=$(date +%s)
  logged "$LOGS/build-$ARCH.log" in_chroot sh -c "cd /build/padpose-$VERSION && \
      DEB_BUILD_OPTIONS='nocheck parallel=2' dpkg-buildpackage -a $ARCH -Pcross,nocheck -us -uc -b"
  t_build=$(( $(date +%s) - t0 ))
  echo "cross build in $t_build s:"
  ls -1 "$CH"/build/*.deb
  for p in libpadpose0 libpadpose-dev padpose-tools python3-padpose; do
    deb="$CH/build/${p}_${VERSION}_$ARCH.deb"
    [ -f "$deb" ] || fail "${p}_${VERSION}_$ARCH.deb was not built"
    [ "$(dpkg-deb -f "$deb" Architecture)" = "$ARCH" ] || fail "$deb is not $ARCH"
  done
  echo "padpose_selftest: $(in_chroot file -b -L "/build/padpose-$VERSION/obj-$TRIPLET/padpose_selftest" | cut -d, -f1-2)"
  if [ -n "$KEEP" ]; then mkdir -p "$KEEP/$ARCH"; cp "$CH"/build/*.deb "$KEEP/$ARCH"/; fi

  # Step 3: the tests under qemu. The C++ packages install into the chroot as foreign packages
  # (their dependencies are there already: no network needed). qemu runs inside the chroot, so the
  # chroot is the library root and its absolute symlinks (the BLAS/LAPACK alternatives OpenCV links)
  # resolve there; qemu-user-static is static, a copy will do.
  STAGE="test"
  step "installing libpadpose0:$ARCH padpose-tools:$ARCH in the chroot"
  logged "$LOGS/install-$ARCH.log" in_chroot sh -c "cd /build && apt-get install -y -q --no-install-recommends \
      ./libpadpose0_${VERSION}_$ARCH.deb ./padpose-tools_${VERSION}_$ARCH.deb"
  Q="/usr/local/bin/$(basename "$QEMU")"
  [ -x "$CH$Q" ] || cp "$QEMU" "$CH$Q"
  step "chroot $CH $Q /usr/bin/padpose_selftest"
  t0=$(date +%s)
  if in_chroot "$Q" /usr/bin/padpose_selftest >"$LOGS/selftest-$ARCH.log" 2>&1; then :; else
    grep -E "^FAIL" "$LOGS/selftest-$ARCH.log" || tail -5 "$LOGS/selftest-$ARCH.log"
    bad "padpose_selftest failed under qemu (log: $LOGS/selftest-$ARCH.log)"
  fi
  t_self=$(( $(date +%s) - t0 ))
  result="$(grep -E '^[0-9]+ passed, [0-9]+ failed$' "$LOGS/selftest-$ARCH.log" | tail -1 || true)"
  echo "${result:-no result line} ($t_self s under qemu)"

  step "the $ARCH python3.11 and python3-padpose:$ARCH under qemu"
  PYR="/opt/py-$ARCH"
  rm -rf "$CH$PYR"; mkdir -p "$CH$PYR"
  for deb in "$CH"/opt/pydebs/*.deb "$CH/build/python3-padpose_${VERSION}_$ARCH.deb"; do
    dpkg-deb -x "$deb" "$CH$PYR"
  done
  L="$PYR/usr/lib/$TRIPLET"
  t0=$(date +%s)
  if in_chroot "$Q" \
      -E PYTHONHOME="$PYR/usr" -E PYTHONPATH="$PYR/usr/lib/python3/dist-packages" -E PYTHONNOUSERSITE=1 \
      -E LD_LIBRARY_PATH="$L:$L/blas:$L/lapack:/usr/lib/$TRIPLET/blas:/usr/lib/$TRIPLET/lapack" \
      "$PYR/usr/bin/python3.11" - >"$LOGS/python-$ARCH.log" 2>&1 <<'EOF'
import platform, numpy as np, padpose
from padpose import _core
print("python", platform.python_version(), platform.machine(), "padpose", padpose.__version__, "from", padpose.__file__)
print("_core", _core.__file__)
assert platform.machine() in ("aarch64", "armv7l", "armv8l"), platform.machine()
cam = padpose.camera_preset("rpi_v2_640x480")
pad = padpose.pad_preset("paper")
# A known pose: the camera 1.2 m above the pad centre, looking straight down (R_pad_cam maps camera
# axes to pad axes; OpenCV camera z forward = pad -z).
R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
C = np.array([0.1, -0.05, 1.2])
P = np.asarray(pad.points())
pc = (P - C) @ R            # pad points in the camera frame
px = np.array([cam.project(list(p)) for p in pc])
est = padpose.estimate_pose(np.ascontiguousarray(px), np.ascontiguousarray(P), cam)
err = float(np.linalg.norm(np.asarray(est.position_m) - C))
print(f"estimate_pose: ok={est.ok} position {np.round(est.position_m, 4).tolist()} truth {C.tolist()} error {err * 1e3:.3f} mm")
assert est.ok and err < 1e-3, (est.reason, err)
EOF
  then cat "$LOGS/python-$ARCH.log"; py="python ok"
  else cat "$LOGS/python-$ARCH.log"; bad "the $ARCH python module failed under qemu (log: $LOGS/python-$ARCH.log)"; py="python FAILED"
  fi
  t_py=$(( $(date +%s) - t0 ))
  discard "$CH"
  t_all=$(( $(date +%s) - t_arch ))
  SUMMARY+=("$ARCH: chroot $t_chroot s ($how), cross build $t_build s, selftest $t_self s (${result:-no result}), $py ($t_py s); $t_all s")
  echo "[$ARCH] done in $t_all s"
done
ARCH=-
STAGE=tests
rm -f "$SRC_TAR"
echo
if [ ${#FAILED[@]} -gt 0 ]; then
  echo "cross_build.sh: ${#FAILED[@]} test(s) failed:"; printf '  %s\n' "${FAILED[@]}"
  exit 1
fi
echo "cross_build.sh: OK (${ARCHES[*]})"
