#!/usr/bin/env bash
# Cross-build the Debian packages for the Raspberry Pi's architectures and test them under qemu.
#
#   tools/cross_build.sh [--arch arm64|armhf]... [--chroot-base DIR] [--keep DIR] [--ref REF]
#
#   --arch         arm64 (Pi 3/4/5 and Zero 2 W with 64-bit Raspberry Pi OS) or armhf (Pi 2/3/4/5 and
#                  Zero 2 W with 32-bit Raspberry Pi OS); repeatable; default: both
#   --chroot-base  where the chroots live (default /var/tmp/padpose-cross); a chroot that exists is reused
#   --keep DIR     copy the cross-built .deb files to DIR/<arch>/
#   --ref REF      the commit to build (default HEAD), taken with git archive
#   --test-only    skip the build: test the packages an earlier run left in the chroot's /build
#
# For each architecture:
#   1. a clean bookworm chroot: mmdebstrap --variant=buildd --architectures=amd64,<arch> bookworm DIR
#      (a chroot, because the host's amd64 -dev packages cannot co-install with the target's);
#   2. apt-get build-dep -a <arch> . and dpkg-buildpackage -a <arch> -Pcross,nocheck -us -uc -b on a clean
#      copy of the tree (git archive of the commit);
#   3. the tests, after the build: the <arch> padpose_selftest under qemu-<cpu>-static with the chroot as
#      its library root, and the <arch> python3-padpose imported (and one pose solved) by the target's own
#      python3.11 under qemu, unpacked beside the chroot's amd64 python (the two cannot co-install).
# Needs root, mmdebstrap, qemu-user-static and access to a Debian mirror (deb.debian.org).
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ARCHES=()
BASE=/var/tmp/padpose-cross
KEEP=""
REF=HEAD
TEST_ONLY=0
MIRROR="${PADPOSE_MIRROR:-http://deb.debian.org/debian}"
while [ $# -gt 0 ]; do
  case "$1" in
    --arch) ARCHES+=("$2"); shift ;;
    --chroot-base) BASE="$2"; shift ;;
    --keep) KEEP="$2"; shift ;;
    --ref) REF="$2"; shift ;;
    --test-only) TEST_ONLY=1 ;;
    -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
    *) echo "cross_build.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done
[ ${#ARCHES[@]} -gt 0 ] || ARCHES=(arm64 armhf)

fail() { echo "cross_build.sh: FAIL: $*" >&2; exit 1; }
FAILED=()
bad() { echo "cross_build.sh: FAIL: $*" >&2; FAILED+=("$*"); }  # a test failed: go on, fail at the end
step() { printf '\n== [%s] %s\n' "$ARCH" "$*"; }
[ "$(id -u)" = 0 ] || fail "needs root (mmdebstrap, chroot)"
command -v mmdebstrap >/dev/null || fail "mmdebstrap is missing: apt-get install mmdebstrap"

CLEAN_ENV=(env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 DEBIAN_FRONTEND=noninteractive)
VERSION="$(dpkg-parsechangelog -l "$ROOT/debian/changelog" -S Version)"
MOUNTED=()
cleanup() {
  rc=$?
  for ((i = ${#MOUNTED[@]} - 1; i >= 0; i--)); do umount -l "${MOUNTED[$i]}" 2>/dev/null || true; done
  exit $rc
}
trap cleanup EXIT

in_chroot() { chroot "$CH" "${CLEAN_ENV[@]}" "$@"; }

for ARCH in "${ARCHES[@]}"; do
  case "$ARCH" in
    arm64) CPU=aarch64; TRIPLET=aarch64-linux-gnu ;;
    armhf) CPU=arm; TRIPLET=arm-linux-gnueabihf ;;
    *) fail "unknown architecture '$ARCH' (arm64 or armhf)" ;;
  esac
  QEMU="$(command -v qemu-$CPU-static || true)"
  [ -n "$QEMU" ] || fail "qemu-$CPU-static is missing: apt-get install qemu-user-static"
  CH="$BASE/bookworm-amd64-$ARCH"
  t_arch=$(date +%s)

  # Step 1: the chroot (made once, reused).
  if [ ! -x "$CH/usr/bin/apt-get" ]; then
    step "mmdebstrap --variant=buildd --architectures=amd64,$ARCH bookworm $CH"
    mkdir -p "$BASE"
    t0=$(date +%s)
    mmdebstrap --variant=buildd --architectures=amd64,"$ARCH" --include=ca-certificates,debhelper,dh-python,cmake \
      bookworm "$CH" "$MIRROR" >"$BASE/mmdebstrap-$ARCH.log" 2>&1 \
      || { tail -30 "$BASE/mmdebstrap-$ARCH.log"; fail "mmdebstrap failed"; }
    echo "chroot made in $(( $(date +%s) - t0 )) s"
  fi
  for m in proc dev; do
    if ! mountpoint -q "$CH/$m"; then mount --rbind "/$m" "$CH/$m"; MOUNTED+=("$CH/$m"); fi
  done
  cp -L /etc/resolv.conf "$CH/etc/resolv.conf" 2>/dev/null || true

  if [ "$TEST_ONLY" = 0 ]; then
  # Step 2: the build dependencies for the target and the cross build, on a clean copy of the tree.
  rm -rf "$CH/build"
  SRC="$CH/build/padpose-$VERSION"
  step "git archive $REF ($(git -C "$ROOT" rev-parse --short "$REF")) to $SRC"
  mkdir -p "$SRC"
  git -C "$ROOT" archive "$REF" | tar -xf - -C "$SRC"
  step "apt-get build-dep -a $ARCH ."
  t0=$(date +%s)
  in_chroot sh -c "apt-get update -qq && apt-get install -y -qq --no-install-recommends crossbuild-essential-$ARCH \
      && cd /build/padpose-$VERSION && apt-get build-dep -y -qq -a $ARCH -Pcross,nocheck ." \
      >"$BASE/build-dep-$ARCH.log" 2>&1 || { tail -30 "$BASE/build-dep-$ARCH.log"; fail "build-dep failed"; }
  echo "build dependencies in $(( $(date +%s) - t0 )) s"
  step "dpkg-buildpackage -a $ARCH -Pcross,nocheck -us -uc -b"
  t0=$(date +%s)
  in_chroot sh -c "cd /build/padpose-$VERSION && DEB_BUILD_OPTIONS='nocheck parallel=2' \
      dpkg-buildpackage -a $ARCH -Pcross,nocheck -us -uc -b" >"$BASE/build-$ARCH.log" 2>&1 \
    || { tail -40 "$BASE/build-$ARCH.log"; fail "cross build failed (log: $BASE/build-$ARCH.log)"; }
  echo "cross build in $(( $(date +%s) - t0 )) s:"
  ls -1 "$CH"/build/*.deb
  for deb in "$CH"/build/*_"$ARCH".deb; do
    dpkg-deb -f "$deb" Architecture | grep -qx "$ARCH" || fail "$deb is not $ARCH"
  done
  file -L "$CH"/build/padpose-$VERSION/obj-$TRIPLET/padpose_selftest 2>/dev/null | sed 's|.*/||' || true
  if [ -n "$KEEP" ]; then mkdir -p "$KEEP/$ARCH"; cp "$CH"/build/*.deb "$KEEP/$ARCH"/; fi
  fi

  # Step 3: the tests, under qemu. The C++ packages install into the chroot as foreign packages.
  # --reinstall: an earlier run may have left the same version installed.
  step "installing libpadpose0:$ARCH padpose-tools:$ARCH in the chroot"
  in_chroot sh -c "cd /build && apt-get install -y -qq --reinstall --no-install-recommends \
      ./libpadpose0_${VERSION}_$ARCH.deb ./padpose-tools_${VERSION}_$ARCH.deb" >"$BASE/install-$ARCH.log" 2>&1 \
    || { tail -20 "$BASE/install-$ARCH.log"; fail "installing the $ARCH packages failed"; }
  # qemu runs inside the chroot, so the chroot is the library root and its absolute symlinks (the
  # BLAS/LAPACK alternatives OpenCV links) resolve there; qemu-user-static is static, a copy will do.
  cp "$QEMU" "$CH/usr/local/bin/"
  Q="/usr/local/bin/$(basename "$QEMU")"
  step "chroot $CH $Q /usr/bin/padpose_selftest"
  t0=$(date +%s)
  in_chroot "$Q" /usr/bin/padpose_selftest >"$BASE/selftest-$ARCH.log" 2>&1 \
    || { grep -E "^FAIL" "$BASE/selftest-$ARCH.log"; bad "the $ARCH padpose_selftest failed under qemu"; }
  echo "$(tail -1 "$BASE/selftest-$ARCH.log") ($(( $(date +%s) - t0 )) s under qemu)"

  # The target's python3.11 with numpy and yaml, unpacked to /opt/py-<arch> in the chroot.
  step "the $ARCH python3 and python3-padpose:$ARCH under qemu"
  PYR="/opt/py-$ARCH"
  rm -rf "$CH$PYR" "$CH/build/py"; mkdir -p "$CH$PYR" "$CH/build/py"
  PYPKGS="python3.11-minimal libpython3.11-minimal libpython3.11-stdlib python3-numpy python3-yaml libyaml-0-2
          libblas3 liblapack3 libgfortran5 libexpat1 zlib1g libffi8 libbz2-1.0 liblzma5"
  in_chroot sh -c "cd /build/py && apt-get download -qq $(for p in $PYPKGS; do printf '%s:%s ' "$p" "$ARCH"; done)" \
    >"$BASE/pydownload-$ARCH.log" 2>&1 || { tail -20 "$BASE/pydownload-$ARCH.log"; fail "downloading the $ARCH python failed"; }
  for deb in "$CH"/build/py/*.deb "$CH"/build/python3-padpose_"${VERSION}"_"$ARCH".deb; do
    dpkg-deb -x "$deb" "$CH$PYR"
  done
  L="$PYR/usr/lib/$TRIPLET"
  in_chroot "$Q" \
      -E PYTHONHOME="$PYR/usr" -E PYTHONPATH="$PYR/usr/lib/python3/dist-packages" -E PYTHONNOUSERSITE=1 \
      -E LD_LIBRARY_PATH="$L:$L/blas:$L/lapack:/usr/lib/$TRIPLET/blas:/usr/lib/$TRIPLET/lapack" \
      "$PYR/usr/bin/python3.11" - <<'EOF' || bad "the $ARCH python module failed under qemu"
import platform, numpy as np, padpose
from padpose import _core
print("python", platform.python_version(), platform.machine(), "padpose", padpose.__version__, "from", padpose.__file__)
assert platform.machine() in ("aarch64", "armv7l", "armv8l"), platform.machine()
cam = padpose.camera_preset("rpi_v2_640x480")
pad = padpose.pad_preset("paper")
# A known pose: the camera 1.2 m above the pad centre, looking straight down (R_pad_cam maps camera
# axes to pad axes; OpenCV camera z forward = pad -z).
R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
C = np.array([0.1, -0.05, 1.2])
P = np.asarray(pad.points())
pc = (P - C) @ R            # pad points in the camera frame
px = np.stack([cam.fx * pc[:, 0] / pc[:, 2] + cam.cx, cam.fy * pc[:, 1] / pc[:, 2] + cam.cy], 1)
if any(abs(d) > 0 for d in cam.dist):
    px = np.array([cam.project(list(p)) for p in pc])
est = padpose.estimate_pose(np.ascontiguousarray(px), np.ascontiguousarray(P), cam)
err = float(np.linalg.norm(np.asarray(est.position_m) - C))
print(f"estimate_pose: ok={est.ok} position {np.round(est.position_m, 4).tolist()} truth {C.tolist()} error {err * 1e3:.3f} mm")
assert est.ok and err < 1e-3, (est.reason, err)
EOF
  echo "[$ARCH] done in $(( $(date +%s) - t_arch )) s"
done
echo
if [ ${#FAILED[@]} -gt 0 ]; then
  echo "cross_build.sh: ${#FAILED[@]} test(s) failed:"; printf '  %s\n' "${FAILED[@]}"
  exit 1
fi
echo "cross_build.sh: OK (${ARCHES[*]})"
