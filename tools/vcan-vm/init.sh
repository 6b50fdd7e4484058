#!/bin/busybox sh
# /init (PID 1) of the vcan-run guest. Copied verbatim into the initramfs by tools/vcan-run; it is not
# edited per run: everything run-specific lives under /vcan-run/ in the initramfs:
#   /vcan-run/config   sourced: VCAN_RUN_NONCE, VCAN_RUN_CWD, VCAN_RUN_QLEN, VCAN_RUN_TIMEOUT (s)
#   /vcan-run/modules  kernel modules to insmod, one file name a line, in load order
#   /vcan-run/env      sourced: `export K='V'` lines from --env
#   /vcan-run/cmd      sourced: one line `'COMMAND' 'ARG'...` (the argv, single-quoted by the host)
# Protocol with the host (all on the serial console, ttyS0):
#   VCAN-RUN-BEGIN-<nonce>            printed right before COMMAND starts (host shows only what follows)
#   VCAN-RUN-END-<nonce> status=N     COMMAND exited with status N
#   VCAN-RUN-END-<nonce> timeout=124      COMMAND ran longer than VCAN_RUN_TIMEOUT and was killed
#   VCAN-RUN-END-<nonce> setup-failed=125   the guest could not prepare vcan0 etc. (message above it)
# The end marker goes out three ways, most trusted first:
#   1. QEMU's isa-debug-exit device (I/O port 0xf4): one byte V written through /dev/port makes QEMU
#      exit at once with status (V << 1) | 1. V = F + 1 for a final status F in 0..125, V = 127 for
#      F >= 126 (the exact value then comes from 2. or 3.). Synchronous: nothing can be left queued.
#   2. the marker line written to /dev/kmsg at emergency level (<0>): printk pushes it through the
#      serial console synchronously, even when the tty layer is backed up.
#   3. the marker line printed on the console tty (asynchronous; the host's last resort).
# Then the console is drained (bounded) and the guest powers off (-no-reboot makes QEMU exit).

/bin/busybox mkdir -p /bin /sbin /usr/bin /usr/sbin /proc /sys /dev /tmp /run /root
/bin/busybox --install -s
export PATH=/opt/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export HOME=/root
unset TERM # the kernel passes TERM=linux; tests should not emit colour codes into CI logs

. /vcan-run/config

# Wait until the serial port's transmit counter stops moving (the tty layer drains asynchronously, so
# powering off right after a write can lose its last bytes). Capped at about 3 s.
drain() {
	last=
	i=0
	while [ $i -lt 60 ]; do
		now=$(grep '^0:' /proc/tty/driver/serial 2>/dev/null)
		[ -n "$now" ] && [ "$now" = "$last" ] && break
		last=$now
		sleep 0.05
		i=$((i + 1))
	done
}

# debug_exit STATUS: QEMU exits now with ((STATUS + 1) << 1) | 1 (STATUS >= 126: (127 << 1) | 1).
debug_exit() {
	v=$(($1 + 1))
	[ "$v" -gt 127 ] && v=127
	[ -c /dev/port ] || return 1
	# shellcheck disable=SC2059 # the format is the octal escape of V
	printf "\\$(printf '%03o' "$v")" | dd of=/dev/port bs=1 seek=244 count=1 conv=notrunc 2>/dev/null
}

finish() { # finish KIND VALUE
	printf 'VCAN-RUN-END-%s %s=%s\n' "$VCAN_RUN_NONCE" "$1" "$2"
	echo "<0>VCAN-RUN-END-$VCAN_RUN_NONCE $1=$2" >/dev/kmsg 2>/dev/null
	drain
	debug_exit "$2"
	poweroff -f
	sleep 5
	echo "vcan-run guest: poweroff failed" # init exiting makes the kernel panic: still a clear failure
	exit 1
}

fail() {
	echo "vcan-run guest: SETUP FAILED: $*"
	finish setup-failed 125
}

mount -t proc proc /proc || fail "mount /proc"
mount -t sysfs sysfs /sys || fail "mount /sys"
mount -t devtmpfs devtmpfs /dev 2>/dev/null || grep -q ' /dev ' /proc/mounts || fail "mount /dev"
mkdir -p /dev/pts /dev/shm
mount -t devpts devpts /dev/pts || fail "mount /dev/pts"
mount -t tmpfs tmpfs /dev/shm || fail "mount /dev/shm"
mount -t tmpfs tmpfs /tmp || fail "mount /tmp"
mount -t tmpfs tmpfs /run || fail "mount /run"
dmesg -n 1 # keep kernel chatter (module loading, etc.) off the console

hostname vcan-guest
busybox ip link set lo up || fail "ip link set lo up"
busybox ip addr add 127.0.0.1/8 dev lo 2>/dev/null # usually already there once lo is up
busybox ip -4 addr show dev lo | grep -q '127\.0\.0\.1' || fail "loopback has no 127.0.0.1"

while read -r mod; do
	[ -n "$mod" ] || continue
	insmod "/lib/modules/vcan-run/$mod" || fail "insmod $mod"
done </vcan-run/modules

# vcan0 for the pair; vcan1..vcan3 for the fleet's other slaves (issue 13: each slave on its own
# bus, as on real tractors).
for n in 0 1 2 3; do
	busybox ip link add dev "vcan$n" type vcan || fail "ip link add dev vcan$n type vcan"
	busybox ip link set "vcan$n" qlen "$VCAN_RUN_QLEN" || fail "ip link set vcan$n qlen $VCAN_RUN_QLEN"
	busybox ip link set up "vcan$n" || fail "ip link set up vcan$n"
done

mkdir -p "$VCAN_RUN_CWD" && cd "$VCAN_RUN_CWD" || fail "cannot cd to $VCAN_RUN_CWD"

printf 'VCAN-RUN-BEGIN-%s\n' "$VCAN_RUN_NONCE"
# A child shell in its own session/process group (so `exit`, `exec` or `set -e` in COMMAND cannot end
# PID 1, and a timeout can kill everything it started); stdin is /dev/null (the console has no input,
# a read from it would hang until the timeout).
setsid /bin/sh -c '. /vcan-run/env && . /vcan-run/cmd' vcan-run </dev/null &
pid=$!
(
	sleep "$VCAN_RUN_TIMEOUT"
	: >/run/vcan-run-timed-out
	kill -TERM -"$pid" 2>/dev/null
	sleep 5
	kill -KILL -"$pid" 2>/dev/null
) </dev/null >/dev/null 2>&1 &
watchdog=$!
wait "$pid"
status=$?
kill "$watchdog" 2>/dev/null
if [ -e /run/vcan-run-timed-out ]; then
	echo "vcan-run guest: COMMAND killed after ${VCAN_RUN_TIMEOUT}s (its status was $status)"
	finish timeout 124
fi
finish status "$status"
