#!/usr/bin/env bash
# Run COMMAND... where a real SocketCAN vcan0 and vcan1 exist, and return its exit status.
#
#   .ci/with-vcan.sh pytest -m vcan
#
# 1. If this host's kernel can give vcan0 (it exists already, or `ip link add ... type vcan` works),
#    the command runs here, unchanged.
# 2. Otherwise (no CONFIG_CAN, as on these VMs and in CI) it fetches Debian's User-Mode Linux kernel,
#    which ships the CAN modules, plus what it needs to run here (a newer libc for it, patchelf, kmod,
#    can-utils), unpacked into a cache folder; nothing is installed on the host. It boots UML on the
#    host's own file system (hostfs), loads can/can-raw/can-bcm/can-dev/vcan, brings up vcan0 and vcan1,
#    runs the command inside in the current folder with the current environment, and returns its status.
#
# Environment: VCAN_CACHE (default ~/.cache/rudder-bench/uml), VCAN_UML_MEM (default 2G),
#              VCAN_FORCE_UML=1 (use UML even where the host could do vcan; for testing this script).
# Needs: bash, apt-get (Debian/Ubuntu), dpkg-deb, network access to deb.debian.org on first use.
set -euo pipefail

die() { printf 'with-vcan: %s\n' "$*" >&2; exit 125; }
say() { printf 'with-vcan: %s\n' "$*" >&2; }

[ $# -gt 0 ] || die "usage: .ci/with-vcan.sh COMMAND [ARG...]"

host_has_vcan() {
    [ "${VCAN_FORCE_UML:-0}" = 1 ] && return 1
    ip link show vcan0 >/dev/null 2>&1 && return 0
    local sudo=""
    [ "$(id -u)" = 0 ] || sudo="sudo -n"
    $sudo modprobe vcan >/dev/null 2>&1 || true
    $sudo ip link add dev vcan0 type vcan >/dev/null 2>&1 || return 1
    $sudo ip link add dev vcan1 type vcan >/dev/null 2>&1 || true
    $sudo ip link set up vcan0 && { $sudo ip link set up vcan1 2>/dev/null || true; }
}

if host_has_vcan; then
    say "host kernel has vcan0; running the command here"
    exec "$@"
fi

CACHE=${VCAN_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/rudder-bench/uml}
ROOT=$CACHE/root            # unpacked packages
LIBC=$ROOT/usr/lib/x86_64-linux-gnu   # trixie's glibc, which the sid UML binary needs
UML=$CACHE/linux.uml        # patched copy of the UML kernel
KEYRING=/usr/share/keyrings/debian-archive-keyring.gpg
MIRROR=${VCAN_MIRROR:-http://deb.debian.org/debian}

# Debian's user-mode-linux before 7.x crashes on CPUs with AMX ("ptrace set fp regs failed"); sid's works.
# Everything else comes from trixie (glibc 2.41, which that binary needs) so kmod and can-utils run
# with the same libc as the kernel binary.
fetch() {
    command -v apt-get >/dev/null && command -v dpkg-deb >/dev/null \
        || die "no vcan0 here and no apt-get/dpkg-deb to fetch User-Mode Linux; on a desktop Linux run 'sudo modprobe vcan'"
    [ -r "$KEYRING" ] || die "missing $KEYRING (package debian-archive-keyring) to check Debian's packages"
    local apt=$CACHE/apt
    rm -rf "$apt" "$ROOT" "$UML"
    mkdir -p "$apt/lists/partial" "$apt/cache/archives/partial" "$apt/debs" "$ROOT"
    cat >"$apt/sources.list" <<EOF
deb [signed-by=$KEYRING] $MIRROR sid main
deb [signed-by=$KEYRING] $MIRROR trixie main
EOF
    # A private apt state: the host's sources, lists and caches are not touched.
    local opts=(-o "Dir::Etc::SourceList=$apt/sources.list" -o "Dir::Etc::SourceParts=/nonexistent"
                -o "Dir::State::Lists=$apt/lists" -o "Dir::Cache=$apt/cache" -o "Debug::NoLocking=1"
                -o "APT::Sandbox::User=$(id -un)" -o "Acquire::Languages=none" -q)
    say "fetching User-Mode Linux (sid) and its helpers (trixie) into $CACHE"
    apt-get "${opts[@]}" --error-on=any update >"$apt/update.log" 2>&1 \
        || die "apt-get update failed (no network to $MIRROR?); see $apt/update.log"
    local pkgs=(user-mode-linux/sid libc6/trixie patchelf/trixie libelf1t64/trixie kmod/trixie
                libkmod2/trixie liblzma5/trixie libzstd1/trixie libssl3t64/trixie can-utils/trixie)
    (cd "$apt/debs" && apt-get "${opts[@]}" download "${pkgs[@]}") >"$apt/download.log" 2>&1 \
        || die "could not download ${pkgs[*]}; see $apt/download.log"
    for deb in "$apt/debs"/*.deb; do dpkg-deb -x "$deb" "$ROOT"; done
    [ -e "$LIBC/ld-linux-x86-64.so.2" ] || die "the trixie libc6 package has no ld-linux-x86-64.so.2"
    local patchelf=("$LIBC/ld-linux-x86-64.so.2" --library-path "$LIBC" "$ROOT/usr/bin/patchelf")
    cp "$ROOT/usr/bin/linux.uml" "$UML"
    "${patchelf[@]}" --set-interpreter "$LIBC/ld-linux-x86-64.so.2" --set-rpath "$LIBC" "$UML"
    for tool in kmod candump cansend cangen canbusload; do
        [ -e "$ROOT/usr/bin/$tool" ] || continue
        "${patchelf[@]}" --set-interpreter "$LIBC/ld-linux-x86-64.so.2" --set-rpath "$LIBC" "$ROOT/usr/bin/$tool"
    done
    mkdir -p "$CACHE/bin"
    for tool in insmod lsmod; do ln -sf "$ROOT/usr/bin/kmod" "$CACHE/bin/$tool"; done
    for tool in candump cansend cangen canbusload cansequence; do
        [ -e "$ROOT/usr/bin/$tool" ] && ln -sf "$ROOT/usr/bin/$tool" "$CACHE/bin/$tool"
    done
    ls "$ROOT"/usr/lib/uml/modules/ >"$CACHE/version"
    say "User-Mode Linux $(cat "$CACHE/version") ready"
}

[ "$(uname -m)" = x86_64 ] || die "User-Mode Linux from Debian is used on x86_64 only; this is $(uname -m)"
[ -x "$UML" ] && [ -s "$CACHE/version" ] || fetch
MODULES=$ROOT/usr/lib/uml/modules/$(head -n1 "$CACHE/version")/kernel

RUN=$(mktemp -d "${TMPDIR:-/tmp}/with-vcan.XXXXXX")
trap 'rm -rf "$RUN"' EXIT
# The command, its folder and its environment, replayed by init inside UML.
{
    export -p | grep -v -E '^declare -x (PWD|OLDPWD|SHLVL|_)='
    printf 'export PATH=%q:"$PATH"\n' "$CACHE/bin"   # can-utils and kmod from the cache
    printf 'cd %q\n' "$PWD"
    printf 'exec'; printf ' %q' "$@"; printf '\n'
} >"$RUN/command.sh"
cat >"$RUN/init" <<EOF
#!/bin/bash
# PID 1 inside User-Mode Linux: mounts, CAN modules, vcan0/vcan1, the command, its status, halt.
export PATH=$CACHE/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
mount -t proc proc /proc; mount -t sysfs sysfs /sys
mount -t tmpfs tmpfs /dev/shm 2>/dev/null
status=126
fail() { echo "with-vcan (inside UML): \$*" >&2; echo \$status >"$RUN/status"; halt -f; }
for mod in net/can/can.ko net/can/can-raw.ko net/can/can-bcm.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
    [ -e "$MODULES/\$mod" ] || continue   # built into this kernel
    insmod "$MODULES/\$mod" || fail "insmod \$mod failed"
done
ip link set up lo
for dev in vcan0 vcan1; do
    ip link add dev \$dev type vcan && ip link set up \$dev || fail "could not bring up \$dev"
done
echo booted >"$RUN/booted"
# through a pipe: the command sees no terminal (the console is one), as in any CI log
bash "$RUN/command.sh" </dev/null 2>&1 | cat
echo \${PIPESTATUS[0]} >"$RUN/status"
sync
halt -f
EOF
chmod +x "$RUN/init"

say "booting User-Mode Linux $(head -n1 "$CACHE/version") with vcan0 and vcan1"
# UML's own exit code does not carry the command's; the status file does. stdin is not the terminal
# (the console would otherwise take it over and leave it raw). The console (the command's output
# included) goes to stdout and to console.log.
"$UML" mem="${VCAN_UML_MEM:-2G}" root=/dev/root rootfstype=hostfs rootflags=/ rw \
    init="$RUN/init" ubd0=/dev/null con=null con0=null,fd:1 quiet </dev/null 2>&1 | tee "$RUN/console.log" || true
if [ ! -s "$RUN/status" ]; then
    tail -n 30 "$RUN/console.log" >&2
    if [ -e "$RUN/booted" ]; then die "the command inside UML ended without a status (killed? out of memory?)"; fi
    die "User-Mode Linux $(head -n1 "$CACHE/version") did not boot to vcan0 (console above; VCAN_CACHE=$CACHE); delete the cache to fetch another version"
fi
exit "$(cat "$RUN/status")"
