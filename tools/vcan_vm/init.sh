#!/bin/busybox sh
# PID 1 of the vcan test VM; tools/vcan_vm/vm.py packs it into the initramfs as /init.
#
# It turns the guest into "this host's userland on a kernel that has vcan": the host's root
# read-only over virtio-9p at /host, tmpfs where programs expect to write, vcan0 up. Then it
# runs, in order, the jobs that the host left on the writable share (jobs/NNN/run.sh),
# chrooted into /host, each in its own session under its own time limit, writes each one's
# output and exit code back to the share, and powers off.
#
# Every failure powers off too, after writing init-failed to the share (when it is mounted):
# the host must never be left waiting for a guest that gave up. If even poweroff fails, PID 1
# exits, the kernel panics, panic=-1 reboots at once and QEMU's -no-reboot ends QEMU.

/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin

say() { echo "vcan-vm: $*"; }

die() {
    say "FAILED: $*"
    if grep -q " /share " /proc/mounts 2>/dev/null; then
        echo "$*" > /share/init-failed
    fi
    sync
    poweroff -f
    exit 1
}

# virtio_pci probes its devices while it loads, but 9pnet_virtio may register a channel a
# moment after insmod returns: retry for a few seconds rather than fail a slow boot.
mount_9p() {
    opts="trans=virtio,version=9p2000.L,msize=262144,$3"
    tries=0
    while ! mount -t 9p -o "$opts" "$1" "$2" 2>/dev/null; do
        tries=$((tries + 1))
        if [ "$tries" -ge 50 ]; then
            mount -t 9p -o "$opts" "$1" "$2"  # once more, with its error on the console
            return
        fi
        sleep 0.1
    done
}

uptime_s() { cut -d' ' -f1 /proc/uptime; }

mount -t proc proc /proc || die "mount proc"
mount -t sysfs sysfs /sys || die "mount sysfs"
mount -t devtmpfs devtmpfs /dev || die "mount devtmpfs"

# In dependency order, as the build resolved it from the modules' own modinfo.
while read -r module; do
    insmod "/lib/modules/$module.ko" || die "insmod $module"
done < /etc/modules-load

mkdir -p /share /host
mount_9p share /share rw || die "mount the share (9p tag 'share')"
# SHARE_PATH: the share's path on the host; CACHE_PATH: a persistent writable folder (may be
# empty); KEEP_PATHS: see below (may be empty).
. /share/vm.conf || die "read vm.conf from the share"

mount_9p hostroot /host ro,cache=loose || die "mount the host's root (9p tag 'hostroot')"
mount -t proc proc /host/proc || die "mount /host/proc"
mount -t sysfs sysfs /host/sys || die "mount /host/sys"
mount -t devtmpfs devtmpfs /host/dev || die "mount /host/dev"
mkdir -p /host/dev/pts /host/dev/shm
# The firmware emulator talks over ptys: devpts next to devtmpfs's /dev/ptmx makes them work.
mount -t devpts -o gid=5,mode=620,ptmxmode=666 devpts /host/dev/pts || die "mount /host/dev/pts"
mount -t tmpfs -o mode=1777 tmpfs /host/dev/shm || die "mount /host/dev/shm"
# KEEP_PATHS: host folders under /tmp the jobs need (a checkout cloned there, a virtualenv
# and its site-packages), one per line, kept visible through the guest's fresh /tmp: each
# is bound aside before the tmpfs goes over /tmp, then bound back at its own path.
keep_paths() {  # $1: save or restore
    set -f
    saved_ifs=$IFS
    IFS='
'
    i=0
    for path in $KEEP_PATHS; do
        [ -n "$path" ] || continue
        i=$((i + 1))
        if [ "$1" = save ]; then
            mkdir -p "/keep/$i" && mount --bind "/host$path" "/keep/$i" || die "keep $path"
        else
            mkdir -p "/host$path" && mount --bind "/keep/$i" "/host$path" || die "bind $path"
        fi
    done
    IFS=$saved_ifs
    set +f
}
keep_paths save
mount -t tmpfs -o mode=1777 tmpfs /host/tmp || die "mount /host/tmp"
keep_paths restore
if [ -d /host/run ]; then
    mount -t tmpfs -o mode=755 tmpfs /host/run || die "mount /host/run"
fi

# The share and the cache appear at the same paths as on the host, so that a command can be
# handed a host path and the host can read what it wrote there. Under /tmp the folder is new
# in the guest's tmpfs; elsewhere it already exists in the read-only view and only needs
# mounting over.
mkdir -p "/host$SHARE_PATH" && mount --bind /share "/host$SHARE_PATH" || die "bind the share at $SHARE_PATH"
if [ -n "$CACHE_PATH" ]; then
    mkdir -p "/host$CACHE_PATH" && mount_9p cache "/host$CACHE_PATH" rw || die "mount the cache at $CACHE_PATH"
fi

ip link set dev lo up || die "bring up lo"
ip link add dev vcan0 type vcan || die "create vcan0"
ip link set dev vcan0 up || die "bring up vcan0"

say "ready at $(uptime_s) s: $(uname -r), vcan0 up"
uptime_s > /share/ready

for job in /share/jobs/*; do
    [ -f "$job/run.sh" ] || continue
    n=${job##*/}
    limit=$(cat "$job/timeout_s")
    start=$(uptime_s)
    # Not a process-group leader (no job control here), so setsid execs in place: $! is the
    # leader of the job's own session, and killing -$! reaches everything the job started.
    setsid env -i chroot /host /bin/sh "$SHARE_PATH/jobs/$n/run.sh" \
        < /dev/null > "$job/stdout" 2> "$job/stderr" &
    pid=$!
    ( sleep "$limit" && touch "$job/timed_out" && kill -KILL "-$pid" ) 2>/dev/null &
    watchdog=$!
    wait "$pid"
    echo "$?" > "$job/returncode"
    kill "$watchdog" 2>/dev/null
    kill -KILL "-$pid" 2>/dev/null
    echo "$start $(uptime_s)" > "$job/uptime"
done

echo "$(uptime_s)" > /share/done
sync
umount "/host$SHARE_PATH" 2>/dev/null
[ -n "$CACHE_PATH" ] && umount "/host$CACHE_PATH" 2>/dev/null
umount /share 2>/dev/null
poweroff -f
exit 1
