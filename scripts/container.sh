#!/usr/bin/env bash
# Builds and checks the vgr container image with podman, pulling nothing from a registry (docs/container.md):
#   1. installs podman and debootstrap from Debian's archive if they are missing;
#   2. makes the base image, Debian 12 minbase by debootstrap imported as $BASE_IMAGE, unless it exists;
#   3. builds the Dockerfile (build, runtime, test and final stages) with --isolation chroot --pull=never,
#      the test stage running `vgr devices` and a tiny fit on PoCL inside the build;
#   4. reports the sizes of the base and the final image.
# Run as root (debootstrap and rootful podman). Exits non-zero when any step fails.
# Environment (defaults in brackets):
#   IMAGE [localhost/vgr], BASE_IMAGE [localhost/vgr-debian12-base], REBUILD_BASE=1 (make the base again)
#   DEBIAN_MIRROR [http://deb.debian.org/debian], DEBIAN_SECURITY [http://deb.debian.org/debian-security]
#   JOBS [1] parallel compiles in the build stage, NICE [10] niceness of the build
#   RUNTIME_EXTRA [none] more Debian packages in the final image, e.g. "mesa-opencl-icd clinfo"
#   STORAGE_DRIVER [podman's own choice, vfs where that does not work], in its own store STORAGE_ROOT
#     [/var/lib/containers/storage-$STORAGE_DRIVER]; BASE_ONLY=1 stops after making the base image
#   TMPDIR [/var/tmp] where the base's root file system is made
set -euo pipefail
cd "$(dirname "$0")/.."

IMAGE="${IMAGE:-localhost/vgr}"
BASE_IMAGE="${BASE_IMAGE:-localhost/vgr-debian12-base}"
DEBIAN_MIRROR="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
DEBIAN_SECURITY="${DEBIAN_SECURITY:-http://deb.debian.org/debian-security}"
JOBS="${JOBS:-1}"
NICE="${NICE:-10}"

say() { echo "container: $*"; }
die() { echo "container: error: $*" >&2; exit 1; }

[ "$(id -u)" -eq 0 ] || die "run as root (debootstrap and podman's image store need it)"

# --- 1. tools ------------------------------------------------------------------------------------------
missing=()
command -v podman >/dev/null || missing+=(podman)
command -v debootstrap >/dev/null || missing+=(debootstrap)
if [ "${#missing[@]}" -gt 0 ]; then
  say "installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# --- storage driver --------------------------------------------------------------------------------------
# Another driver than the store's own needs a store of its own (podman refuses to open a store made with
# another driver: "database configuration mismatch").
PODMAN=(podman)
if [ -z "${STORAGE_DRIVER:-}" ] && ! podman info >/dev/null 2>&1; then
  say "podman's default storage does not work here: $(podman info 2>&1 | tail -1); using vfs"
  STORAGE_DRIVER=vfs
fi
if [ -n "${STORAGE_DRIVER:-}" ]; then
  PODMAN+=(--storage-driver "$STORAGE_DRIVER" --root "${STORAGE_ROOT:-/var/lib/containers/storage-$STORAGE_DRIVER}")
fi
"${PODMAN[@]}" info >/dev/null || die "podman info fails: $("${PODMAN[@]}" info 2>&1 | tail -1)"
say "podman $(podman --version | awk '{print $3}'), storage $("${PODMAN[@]}" info --format '{{.Store.GraphDriverName}}')"

# --- 2. base image ---------------------------------------------------------------------------------------
if [ "${REBUILD_BASE:-0}" = 1 ] || ! "${PODMAN[@]}" image exists "$BASE_IMAGE"; then
  root="$(mktemp -d "${TMPDIR:-/var/tmp}/vgr-rootfs.XXXXXX")"
  chmod 755 "$root"  # the image's / (mktemp makes it 0700: no other user could enter it)
  cleanup() {
    # debootstrap mounts proc and sys inside the root; never delete through a mount left behind.
    for m in proc sys dev/pts dev; do mountpoint -q "$root/$m" 2>/dev/null && umount -l "$root/$m" || true; done
    rm -rf --one-file-system "$root"
  }
  trap cleanup EXIT
  say "debootstrap bookworm (minbase) from $DEBIAN_MIRROR"
  t0=$SECONDS
  debootstrap --variant=minbase bookworm "$root" "$DEBIAN_MIRROR" > "$root.log" 2>&1 \
    || { tail -20 "$root.log" >&2; die "debootstrap failed (log: $root.log)"; }
  rm -f "$root.log"
  # The same suites as the host: the point release, its updates and the security archive.
  rm -f "$root/etc/apt/sources.list"
  cat > "$root/etc/apt/sources.list.d/debian.sources" <<EOF
Types: deb
URIs: $DEBIAN_MIRROR
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: $DEBIAN_SECURITY
Suites: bookworm-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
  cp /etc/resolv.conf "$root/etc/resolv.conf"
  chroot "$root" /bin/sh -c 'export DEBIAN_FRONTEND=noninteractive; apt-get update -qq &&
      apt-get upgrade -y -qq >/dev/null && apt-get clean' || die "apt-get upgrade in the base failed"
  rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin "$root"/var/log/apt "$root"/var/log/dpkg.log
  : > "$root/etc/resolv.conf"
  : > "$root/etc/hostname"
  say "importing $BASE_IMAGE ($(du -sh --one-file-system "$root" | cut -f1) on disk, $((SECONDS - t0)) s so far)"
  tar -C "$root" --numeric-owner --one-file-system -cf - . \
    | "${PODMAN[@]}" import --change 'CMD ["/bin/bash"]' --message "Debian 12 minbase by debootstrap" \
        - "$BASE_IMAGE" >/dev/null
  cleanup
  trap - EXIT
  say "base image made in $((SECONDS - t0)) s"
else
  say "base image $BASE_IMAGE exists (REBUILD_BASE=1 makes it again)"
fi

if [ "${BASE_ONLY:-0}" = 1 ]; then
  say "base image $BASE_IMAGE: $("${PODMAN[@]}" image inspect --format '{{.Size}}' "$BASE_IMAGE") bytes (BASE_ONLY=1: no build)"
  exit 0
fi

# --- 3. build --------------------------------------------------------------------------------------------
say "building $IMAGE (JOBS=$JOBS, nice $NICE)"
t0=$SECONDS
nice -n "$NICE" "${PODMAN[@]}" build --isolation chroot --pull=never \
  --build-arg BASE_IMAGE="$BASE_IMAGE" --build-arg JOBS="$JOBS" --build-arg RUNTIME_EXTRA="${RUNTIME_EXTRA:-}" \
  -t "$IMAGE" -f Dockerfile . || die "podman build failed"
build_s=$((SECONDS - t0))

# --- 4. report -------------------------------------------------------------------------------------------
size() { "${PODMAN[@]}" image inspect --format '{{.Size}}' "$1"; }
mb() { awk -v b="$1" 'BEGIN { printf "%.0f MB", b / 1e6 }'; }
base_b="$(size "$BASE_IMAGE")"
final_b="$(size "$IMAGE")"
say "build took ${build_s} s"
say "base image  $BASE_IMAGE: $base_b bytes ($(mb "$base_b"))"
say "final image $IMAGE: $final_b bytes ($(mb "$final_b"))"
"${PODMAN[@]}" images --filter reference="$IMAGE" --filter reference="$BASE_IMAGE"
# The test stage's report, read from the image's files (podman run may not work on the build machine).
mnt="$("${PODMAN[@]}" image mount "$IMAGE")"
say "the test stage's report, as kept in the image:"
tr '\r' '\n' < "$mnt/usr/local/share/vgr/container-check.txt" | grep -v '^ *$' | tail -n 12
"${PODMAN[@]}" image unmount "$IMAGE" >/dev/null
