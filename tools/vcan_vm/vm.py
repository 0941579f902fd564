"""Run commands where a real Linux kernel has ``vcan0``: natively if this machine has one, else
inside a QEMU (TCG) guest that boots Debian's kernel with this machine's own userland.

The guest is this host seen through a different kernel: the host's root filesystem is mounted
read-only over virtio-9p and chrooted into, so the same Python, site-packages and editable
checkout run inside, just slower (TCG emulates every instruction). A writable 9p share
carries the jobs in and their results out; ``tools/vcan_vm/init.sh`` is the guest's PID 1.

The image is built from Debian packages only (``apt-get download`` of the kernel and
``busybox-static``, unpacked with ``dpkg -x``) and cached under ``build/vcan-vm/``.

    python tools/vcan_vm/vm.py build [--refresh]        # or tools/vcan_vm/build.sh
    python tools/vcan_vm/vm.py run [--timeout S] -- 'python3 -c "import can"'   # or run.sh

The tests import it as ``vm`` (tests/vcan/conftest.py puts this folder on ``sys.path``).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import fcntl
import gzip
import hashlib
import json
import lzma
import os
import re
import shlex
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
INIT_SCRIPT = REPO_ROOT / "tools" / "vcan_vm" / "init.sh"
BUILD_DIR = Path(os.environ.get("ROVER_HIL_VCAN_VM_DIR") or REPO_ROOT / "build" / "vcan-vm").resolve()

QEMU = "qemu-system-x86_64"
QEMU_APT_PACKAGE = "qemu-system-x86"
KERNEL_META_PACKAGE = "linux-image-amd64"
BUSYBOX_PACKAGE = "busybox-static"
# The rest comes from each module's own "depends=": virtio, virtio_ring, 9pnet, netfs,
# fscache, can, can-dev on Debian's 6.1; another kernel may need others or have some built in.
# can-bcm is for python-can's send_periodic; virtio-rng so that nothing inside waits on entropy.
WANTED_MODULES = ("virtio_pci", "9pnet_virtio", "9p", "can_raw", "can_bcm", "vcan", "virtio_rng")
# Bump when the image's layout changes in a way init.sh's text does not show.
RECIPE_VERSION = 2

# Ready in 3-7 s here (PVH boot, TCG); a loaded CI machine may take several times that.
BOOT_TIMEOUT_S = 180.0
MEMORY_MB = 1024
CPUS = 2

# Everything else in the job's environment is set here, so that the guest and a native run see
# the same one: the host's environment is not copied into the guest (and need not be).
PASSED_THROUGH_ENV = ("PYTHONPATH", "PYTHONHASHSEED", "CI")
PASSED_THROUGH_ENV_PREFIXES = ("ROVER_HIL_",)


class VcanVMError(RuntimeError):
    """The VM could not be built or booted, or did not hand back its results."""


@dataclass(frozen=True)
class Job:
    """One shell command (``/bin/sh``), run with its own time limit in ``cwd``."""

    name: str
    command: str
    timeout_s: float
    cwd: Path = REPO_ROOT
    env: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Result:
    name: str
    returncode: int
    stdout: str
    stderr: str
    duration_s: float
    timed_out: bool
    where: str  # "vm" or "native"

    def describe(self) -> str:
        """Everything a failed assertion needs to say."""
        state = f"timed out after {self.duration_s:.1f} s" if self.timed_out else f"exit {self.returncode}"
        return (
            f"job {self.name!r} ({self.where}): {state}, {self.duration_s:.2f} s\n"
            f"--- stdout ---\n{self.stdout[-4000:]}\n--- stderr ---\n{self.stderr[-4000:]}"
        )


@dataclass(frozen=True)
class Image:
    kernel: Path
    initramfs: Path
    kernel_release: str
    info: dict


@dataclass(frozen=True)
class Boot:
    """How the last boot went, for timings and post-mortems."""

    wall_s: float  # QEMU start to QEMU exit
    ready_s: float  # QEMU start until the guest said it was ready (vcan0 up)
    guest_ready_uptime_s: float  # the guest kernel's own uptime at that point
    console_log: str


# --------------------------------------------------------------------------------------------
# Where: native or VM


def native_vcan_available() -> bool:
    """True if this machine's kernel has an interface vcan0 that is a CAN device."""
    try:
        # ARPHRD_CAN: a vcan (or real CAN) device, not merely something named vcan0.
        return Path("/sys/class/net/vcan0/type").read_text().strip() == "280"
    except OSError:
        return False


def vm_missing_requirements(building: bool = True) -> list[str]:
    """What this machine lacks to boot the VM (and, if ``building``, to build its image), each
    said as what to do about it."""
    missing = []
    if shutil.which(QEMU) is None:
        missing.append(f"{QEMU} is not installed: apt-get install {QEMU_APT_PACKAGE}")
    for tool, package in (("apt-get", "apt"), ("apt-cache", "apt"), ("dpkg", "dpkg")):
        if building and shutil.which(tool) is None:
            missing.append(f"{tool} is not installed (Debian's {package}): the image is built from .debs")
    return missing


# --------------------------------------------------------------------------------------------
# Building the image


def _log_stderr(message: str) -> None:
    print(f"vcan-vm: {message}", file=sys.stderr, flush=True)


def _run(cmd: Sequence[str], what: str, **kwargs) -> subprocess.CompletedProcess:
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    except OSError as exc:
        raise VcanVMError(f"{what}: cannot run {cmd[0]}: {exc}") from exc
    if done.returncode != 0:
        output = done.stderr.strip() or done.stdout.strip()
        raise VcanVMError(f"{what}: `{shlex.join(cmd)}` exited {done.returncode}:\n{output}")
    return done


def _apt_options() -> list[str]:
    # As root, apt drops to _apt for downloads and warns when _apt cannot write the folder;
    # the folder is ours, so download as ourselves.
    return ["-o", "APT::Sandbox::User=root"] if os.geteuid() == 0 else []


def _apt_update(reason: str, log: Callable[[str], None]) -> None:
    if os.geteuid() != 0:
        raise VcanVMError(f"{reason}; as root, run `apt-get update` (needed once on a fresh machine)")
    log(f"{reason}: running apt-get update")
    _run(["apt-get", *_apt_options(), "update", "-q"], "apt-get update", timeout=600)


def _kernel_package(log: Callable[[str], None]) -> str:
    """The versioned kernel package (linux-image-6.1.0-58-amd64) that the meta-package pulls in."""

    def ask() -> str | None:
        done = subprocess.run(
            ["apt-cache", "depends", KERNEL_META_PACKAGE], capture_output=True, text=True, timeout=120
        )
        found = re.findall(r"^\s*Depends:\s*(linux-image-\S+)", done.stdout, re.MULTILINE)
        return found[0] if done.returncode == 0 and found else None

    package = ask()
    if package is None:
        _apt_update(f"apt knows no {KERNEL_META_PACKAGE}", log)
        package = ask()
    if package is None:
        raise VcanVMError(f"apt-cache depends {KERNEL_META_PACKAGE} names no linux-image, even updated")
    return package


def _download(packages: Sequence[str], dest: Path, log: Callable[[str], None]) -> None:
    cmd = ["apt-get", *_apt_options(), "download", "-q", *packages]
    # Into a folder of its own first: an interrupted download must not leave a truncated .deb
    # where the next build would take it for a cached one.
    with tempfile.TemporaryDirectory(prefix="download-", dir=dest) as scratch:
        try:
            _run(cmd, "apt-get download", cwd=scratch, timeout=900)
        except VcanVMError as first:
            # Stale package lists name versions that the archive has since dropped.
            _apt_update(f"download failed ({str(first).splitlines()[-1]})", log)
            _run(cmd, "apt-get download", cwd=scratch, timeout=900)
        for deb in Path(scratch).glob("*.deb"):
            deb.rename(dest / deb.name)


def _one_deb(folder: Path, package: str) -> Path | None:
    found = sorted(folder.glob(f"{package}_*.deb"))
    return found[-1] if found else None


def _elf_modinfo(path: Path) -> dict[str, str]:
    """The key=value strings of a kernel module's .modinfo section (depends, name, ...).

    Debian's package ships no modules.dep (its postinst runs depmod), and kmod need not be
    installed here, so this reads the section itself: little-endian ELF64, as x86-64 is."""
    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise VcanVMError(f"{path} is not a little-endian ELF64 module")
    (shoff,) = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQ", data, shoff + i * shentsize) for i in range(shnum)]
    names_offset = sections[shstrndx][4]
    for name_offset, _type, _flags, _addr, offset, size in sections:
        start = names_offset + name_offset
        if data[start : data.index(b"\0", start)] == b".modinfo":
            pairs = data[offset : offset + size].decode("utf-8", "replace").split("\0")
            return dict(pair.split("=", 1) for pair in pairs if "=" in pair)
    raise VcanVMError(f"{path} has no .modinfo section")


def _module_key(name: str) -> str:
    # The kernel treats - and _ in module names as the same character; files use either.
    return name.replace("-", "_")


def resolve_modules(modules_dir: Path, wanted: Sequence[str] = WANTED_MODULES) -> list[Path]:
    """The .ko files to insmod, dependencies first; built-in modules are left out."""
    available = {_module_key(p.name.removesuffix(".ko")): p for p in modules_dir.rglob("*.ko")}
    builtin_file = modules_dir / "modules.builtin"
    builtin_lines = builtin_file.read_text().split() if builtin_file.exists() else []
    builtin = {_module_key(Path(line).name.removesuffix(".ko")) for line in builtin_lines}
    order: list[Path] = []
    visiting: set[str] = set()
    done: set[str] = set()

    def visit(name: str, needed_by: str) -> None:
        key = _module_key(name)
        if key in done or key in builtin:
            return
        if key in visiting:
            raise VcanVMError(f"module dependency cycle through {key}")
        if key not in available:
            raise VcanVMError(f"kernel module {key} (for {needed_by}) is not in {modules_dir} nor built in")
        visiting.add(key)
        depends = _elf_modinfo(available[key]).get("depends", "")
        for dep in filter(None, depends.split(",")):
            visit(dep, key)
        visiting.discard(key)
        done.add(key)
        order.append(available[key])

    for name in wanted:
        visit(name, "the VM")
    return order


class _Cpio:
    """An initramfs in the kernel's "newc" cpio format, written from memory: no cpio tool, no
    root needed for the device node, and every timestamp 0 so equal inputs give equal bytes."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._ino = 0

    def _entry(self, name: str, mode: int, data: bytes = b"", rdev: tuple[int, int] = (0, 0)) -> None:
        self._ino += 1
        encoded = name.encode() + b"\0"
        fields = (self._ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev[0], rdev[1], len(encoded), 0)
        header = b"070701" + b"".join(b"%08X" % value for value in fields)
        # newc pads the header+name, and the data, to multiples of 4 bytes.
        name_pad = b"\0" * (-(len(header) + len(encoded)) % 4)
        self._parts += [header, encoded, name_pad, data, b"\0" * (-len(data) % 4)]

    def directory(self, name: str) -> None:
        self._entry(name, 0o040755)

    def file(self, name: str, data: bytes, executable: bool = False) -> None:
        self._entry(name, 0o100755 if executable else 0o100644, data)

    def char_device(self, name: str, major: int, minor: int) -> None:
        self._entry(name, 0o020600, rdev=(major, minor))

    def finish(self) -> bytes:
        self._entry("TRAILER!!!", 0)
        return b"".join(self._parts)


def _has_pvh_note(elf: bytes) -> bool:
    """True if an ELF64 kernel has the Xen PVH entry note (XEN_ELFNOTE_PHYS32_ENTRY, 18) that
    lets QEMU start it directly, without the bzImage's own decompressor."""
    if elf[:4] != b"\x7fELF" or elf[4] != 2:
        return False
    (phoff,) = struct.unpack_from("<Q", elf, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", elf, 0x36)
    for i in range(phnum):
        p_type, _flags, offset = struct.unpack_from("<IIQ", elf, phoff + i * phentsize)
        (size,) = struct.unpack_from("<Q", elf, phoff + i * phentsize + 0x20)
        if p_type != 4:  # PT_NOTE
            continue
        at, end = offset, offset + size
        while at + 12 <= end:
            namesz, descsz, note_type = struct.unpack_from("<III", elf, at)
            name = elf[at + 12 : at + 12 + namesz]
            if name == b"Xen\0" and note_type == 18:
                return True
            at += 12 + (namesz + 3) // 4 * 4 + (descsz + 3) // 4 * 4
    return False


def _pvh_vmlinux(bzimage: bytes) -> bytes | None:
    """The uncompressed kernel inside a bzImage, if it can boot by PVH entry, else None.

    Under TCG, the bzImage's decompressor takes 3-4 s of each boot (Debian compresses with
    xz); decompressing once here and booting the ELF by its PVH entry skips that."""
    formats = ((b"\xfd7zXZ\x00", lambda: lzma.LZMADecompressor(lzma.FORMAT_XZ)),
               (b"\x1f\x8b\x08", lambda: zlib.decompressobj(16 + zlib.MAX_WBITS)))
    for magic, decompressor in formats:
        # As the kernel's scripts/extract-vmlinux: the magic may also occur by chance earlier.
        at = bzimage.find(magic)
        for _ in range(8):
            if at < 0:
                break
            try:
                elf = decompressor().decompress(bzimage[at:])
            except (lzma.LZMAError, zlib.error):
                elf = b""
            if elf[:4] == b"\x7fELF":
                return elf if _has_pvh_note(elf) else None
            at = bzimage.find(magic, at + 1)
    return None


def _recipe_hash() -> str:
    recipe = {"version": RECIPE_VERSION, "modules": WANTED_MODULES, "init": INIT_SCRIPT.read_text()}
    return hashlib.sha256(json.dumps(recipe, sort_keys=True).encode()).hexdigest()[:16]


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    # Two pytest processes (or a test and a hand-run build) must not assemble the same files.
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _cached_image() -> Image | None:
    stamp = BUILD_DIR / "image.json"
    try:
        info = json.loads(stamp.read_text())
    except (OSError, ValueError):
        return None
    image = Image(BUILD_DIR / info["kernel"], BUILD_DIR / info["initramfs"], info["kernel_release"], info)
    if info.get("recipe") != _recipe_hash() or not (image.kernel.exists() and image.initramfs.exists()):
        return None
    return image


def build(refresh: bool = False, log: Callable[[str], None] = _log_stderr) -> Image:
    """The kernel and initramfs, built once and cached under BUILD_DIR.

    Cached packages are reused without asking apt, so a warm build needs no network and no
    package lists; ``refresh`` forgets them and takes what apt offers now. A change to
    init.sh or the module list rebuilds the initramfs from the cached packages."""
    with _locked(BUILD_DIR / ".lock"):
        if not refresh and (image := _cached_image()) is not None:
            return image
        missing = [m for m in vm_missing_requirements(building=True) if not m.startswith(QEMU)]
        if missing:
            raise VcanVMError("cannot build the vcan VM's image:\n  " + "\n  ".join(missing))
        started = time.monotonic()
        debs = BUILD_DIR / "debs"
        if refresh and debs.exists():
            shutil.rmtree(debs)
        debs.mkdir(parents=True, exist_ok=True)
        kernel_deb = next(iter(sorted(debs.glob("linux-image-*.deb"), reverse=True)), None)
        busybox_deb = _one_deb(debs, BUSYBOX_PACKAGE)
        wanted = []
        if kernel_deb is None:
            wanted.append(_kernel_package(log))
        if busybox_deb is None:
            wanted.append(BUSYBOX_PACKAGE)
        if wanted:
            log(f"downloading {' '.join(wanted)} into {debs}")
            _download(wanted, debs, log)
            kernel_deb = next(iter(sorted(debs.glob("linux-image-*.deb"), reverse=True)), None)
            busybox_deb = _one_deb(debs, BUSYBOX_PACKAGE)
        if kernel_deb is None or busybox_deb is None:
            raise VcanVMError(f"apt-get download left no kernel or busybox package in {debs}")

        log(f"unpacking {kernel_deb.name} and {busybox_deb.name}")
        with tempfile.TemporaryDirectory(prefix="unpack-", dir=BUILD_DIR) as scratch:
            root = Path(scratch)
            for deb, into in ((kernel_deb, root / "kernel"), (busybox_deb, root / "busybox")):
                what = f"dpkg -x {deb.name} (damaged? tools/vcan_vm/build.sh --refresh fetches it anew)"
                _run(["dpkg", "-x", str(deb), str(into)], what, timeout=600)
            vmlinuz = sorted((root / "kernel" / "boot").glob("vmlinuz-*"))
            if len(vmlinuz) != 1:
                raise VcanVMError(f"{kernel_deb.name} holds {len(vmlinuz)} vmlinuz files, not one")
            release = vmlinuz[0].name.removeprefix("vmlinuz-")
            # /lib on bookworm; /usr/lib once Debian's kernel packages follow the merged /usr.
            candidates = [root / "kernel" / sub / "modules" / release for sub in ("lib", "usr/lib")]
            modules_dir = next((d for d in candidates if d.is_dir()), None)
            if modules_dir is None:
                raise VcanVMError(f"{kernel_deb.name} has no lib/modules/{release}")
            modules = resolve_modules(modules_dir)
            busybox = root / "busybox" / "bin" / "busybox"
            if not busybox.exists():
                raise VcanVMError(f"{busybox_deb.name} has no bin/busybox")

            cpio = _Cpio()
            for folder in ("bin", "sbin", "usr", "usr/bin", "usr/sbin", "dev", "proc", "sys", "etc", "lib",
                           "lib/modules", "share", "host", "tmp"):
                cpio.directory(folder)
            # The kernel opens /dev/console for PID 1 before init can mount devtmpfs.
            cpio.char_device("dev/console", 5, 1)
            cpio.file("bin/busybox", busybox.read_bytes(), executable=True)
            cpio.file("init", INIT_SCRIPT.read_bytes(), executable=True)
            names = []
            for module in modules:
                name = _module_key(module.name.removesuffix(".ko"))
                names.append(name)
                cpio.file(f"lib/modules/{name}.ko", module.read_bytes())
            cpio.file("etc/modules-load", "".join(f"{n}\n" for n in names).encode())

            bzimage = vmlinuz[0].read_bytes()
            elf = _pvh_vmlinux(bzimage)
            kernel_out = BUILD_DIR / (f"vmlinux-{release}" if elf else f"vmlinuz-{release}")
            initramfs_out = BUILD_DIR / f"initramfs-{release}.cpio.gz"
            # Written aside and renamed, so that an interrupted build never leaves half a file.
            part = kernel_out.with_name(kernel_out.name + ".part")
            part.write_bytes(elf or bzimage)
            part.rename(kernel_out)
            part = initramfs_out.with_name(initramfs_out.name + ".part")
            part.write_bytes(gzip.compress(cpio.finish(), compresslevel=6, mtime=0))
            part.rename(initramfs_out)

        info = {
            "recipe": _recipe_hash(),
            "kernel": kernel_out.name,
            "initramfs": initramfs_out.name,
            "kernel_release": release,
            "kernel_boot": "PVH entry of the uncompressed ELF" if elf else "bzImage",
            "kernel_deb": kernel_deb.name,
            "busybox_deb": busybox_deb.name,
            "modules": names,
        }
        (BUILD_DIR / "image.json.part").write_text(json.dumps(info, indent=2) + "\n")
        (BUILD_DIR / "image.json.part").rename(BUILD_DIR / "image.json")
        for stale in [*BUILD_DIR.glob("vmlinu[xz]-*"), *BUILD_DIR.glob("initramfs-*")]:
            if stale not in (kernel_out, initramfs_out):
                stale.unlink()
        log(f"built {initramfs_out.name} ({len(names)} modules) in {time.monotonic() - started:.1f} s")
        return Image(kernel_out, initramfs_out, release, info)


# --------------------------------------------------------------------------------------------
# Jobs: the same script runs natively and in the guest


def _job_env(run_dir: Path) -> dict[str, str]:
    # Python first: the same interpreter (and site-packages) as the one running the tests,
    # without pyenv's shims, which are shell scripts and slow under TCG.
    python_bin = str(Path(sys.executable).parent)
    env = {
        "PATH": f"{python_bin}:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
        "LANG": "C.UTF-8",
        "HOME": os.environ.get("HOME", "/tmp"),
        "TMPDIR": "/tmp",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONUNBUFFERED": "1",
        "MPLBACKEND": "Agg",
        "VCAN_RUN_DIR": str(run_dir),
    }
    for name, value in os.environ.items():
        if name in PASSED_THROUGH_ENV or name.startswith(PASSED_THROUGH_ENV_PREFIXES):
            env[name] = value
    return env


def _write_jobs(jobs: Sequence[Job], run_dir: Path, extra_env: Mapping[str, str]) -> list[Path]:
    names = [job.name for job in jobs]
    if len(set(names)) != len(names):
        raise ValueError(f"job names must be unique: {names}")
    # A run folder used again holds the last batch's jobs: the guest would run those too.
    shutil.rmtree(run_dir / "jobs", ignore_errors=True)
    folders = []
    for index, job in enumerate(jobs):
        folder = run_dir / "jobs" / f"{index:03d}"
        folder.mkdir(parents=True)
        env = {**_job_env(run_dir), **extra_env, **job.env}
        lines = [f"# job {job.name!r}, written by tools/vcan_vm/vm.py"]
        lines += [f"export {name}={shlex.quote(value)}" for name, value in sorted(env.items())]
        lines += ['mkdir -p "$HOME"', f"cd {shlex.quote(str(job.cwd))} || exit 125", job.command, ""]
        (folder / "run.sh").write_text("\n".join(lines))
        # Whole seconds: busybox sleep in the guest takes them; never round a limit down to 0.
        (folder / "timeout_s").write_text(f"{max(1, round(job.timeout_s))}\n")
        (folder / "name").write_text(job.name)
        folders.append(folder)
    return folders


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except FileNotFoundError:
        return ""


_LIBC = ctypes.CDLL(None, use_errno=True)


def _set_parent_death_signal() -> None:
    # If the test process dies (even by SIGKILL), its children die with it: no orphaned QEMU.
    _LIBC.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _kill_group(process: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=30)


def run_natively(jobs: Sequence[Job], run_dir: Path) -> dict[str, Result]:
    """The jobs on this machine's kernel, one at a time, each in its own process group."""
    results = {}
    for job, folder in zip(jobs, _write_jobs(jobs, run_dir, {}), strict=True):
        started = time.monotonic()
        with (folder / "stdout").open("wb") as out, (folder / "stderr").open("wb") as err:
            process = subprocess.Popen(
                ["/bin/sh", str(folder / "run.sh")],
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=err,
                env={},
                start_new_session=True,
                preexec_fn=_set_parent_death_signal,
            )
            timed_out = False
            try:
                returncode = process.wait(timeout=max(1, round(job.timeout_s)))
            except subprocess.TimeoutExpired:
                timed_out = True
                returncode = None
            finally:
                # Also whatever the job left running in its group, as the guest does.
                _kill_group(process)
            if returncode is None:
                returncode = process.returncode
        results[job.name] = Result(
            name=job.name,
            # As a shell reports a signal, and as the guest's init does.
            returncode=128 - returncode if returncode < 0 else returncode,
            stdout=_read(folder / "stdout"),
            stderr=_read(folder / "stderr"),
            duration_s=time.monotonic() - started,
            timed_out=timed_out,
            where="native",
        )
    return results


def paths_the_jobs_need() -> list[Path]:
    """The host folders a job's Python needs: the checkout, the running interpreter's
    prefixes and executable's folder (a virtualenv), its site-packages, the folders on
    PYTHONPATH, and where rover_hil is imported from (an editable install's source)."""
    import importlib.util
    import site

    paths = [REPO_ROOT, Path(sys.prefix), Path(sys.exec_prefix), Path(sys.base_prefix),
             Path(sys.executable).parent]
    with contextlib.suppress(AttributeError):  # an old virtualenv's site has neither
        paths += [Path(p) for p in site.getsitepackages()]
        paths.append(Path(site.getusersitepackages()))
    paths += [Path(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    with contextlib.suppress(ImportError, ValueError):
        spec = importlib.util.find_spec("rover_hil")
        if spec is not None and spec.origin:
            paths.append(Path(spec.origin).parents[1])
    return paths


def kept_through_tmp(paths: Sequence[Path | str], tmp: str = "/tmp") -> list[str]:
    """Of ``paths``, those under ``tmp`` (which the guest mounts afresh), absolute and
    resolved, each once, and none inside another (binding the outer one keeps it), sorted."""
    root = Path(tmp)
    under = set()
    for path in paths:
        absolute = Path(os.path.abspath(path))
        for candidate in (absolute, Path(os.path.realpath(absolute))):
            if candidate != root and candidate.is_relative_to(root):
                under.add(candidate)
    outermost = [p for p in under if not any(p != q and p.is_relative_to(q) for q in under)]
    return sorted(str(p) for p in outermost)


def _qemu_path(path: Path) -> str:
    return str(path).replace(",", ",,")  # QEMU's option syntax doubles a literal comma


class VcanVM:
    """Boots the guest once per ``run_batch``; every call is a fresh VM."""

    def __init__(self, image: Image | None = None, memory_mb: int = MEMORY_MB, cpus: int = CPUS,
                 boot_timeout_s: float = BOOT_TIMEOUT_S) -> None:
        missing = vm_missing_requirements(building=image is None and _cached_image() is None)
        if missing:
            raise VcanVMError("cannot run the vcan VM:\n  " + "\n  ".join(missing))
        self.image = image or build()
        self.memory_mb = memory_mb
        self.cpus = cpus
        self.boot_timeout_s = boot_timeout_s
        self.last_boot: Boot | None = None
        self.cache_dir = BUILD_DIR / "guest-cache"

    def command_line(self, run_dir: Path) -> list[str]:
        return [
            QEMU,
            # /dev/kvm exists here but a KVM guest hung: software emulation only.
            "-accel", "tcg",
            "-machine", "pc",
            # TCG's "max" has SSE4.2 and POPCNT, which numpy's and numba's builds expect.
            "-cpu", "max",
            "-m", str(self.memory_mb),
            "-smp", str(self.cpus),
            "-nodefaults", "-no-user-config", "-nographic", "-monitor", "none",
            "-chardev", f"file,id=console,path={_qemu_path(run_dir / 'console.log')}",
            "-serial", "chardev:console",
            "-no-reboot",
            "-kernel", _qemu_path(self.image.kernel),
            "-initrd", _qemu_path(self.image.initramfs),
            "-append", "console=ttyS0 rdinit=/init panic=-1 quiet loglevel=4",
            "-fsdev", "local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap",
            "-device", "virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot",
            "-fsdev", f"local,id=share,path={_qemu_path(run_dir)},security_model=none",
            "-device", "virtio-9p-pci,fsdev=share,mount_tag=share",
            "-fsdev", f"local,id=cache,path={_qemu_path(self.cache_dir)},security_model=none",
            "-device", "virtio-9p-pci,fsdev=cache,mount_tag=cache",
            "-device", "virtio-rng-pci",
        ]  # fmt: skip

    def run_batch(self, jobs: Sequence[Job], run_dir: Path) -> dict[str, Result]:
        """All jobs in one boot, in order; results keyed by job name."""
        run_dir = run_dir.resolve()
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        guest_env = {
            # The host's root is read-only in the guest and /tmp a fresh tmpfs.
            "HOME": "/tmp/vcan-home",
            "MPLCONFIGDIR": "/tmp/vcan-home/matplotlib",
            # Persistent, unlike /tmp: numba's compile of the plant takes minutes under TCG.
            "NUMBA_CACHE_DIR": str(self.cache_dir / "numba"),
        }
        folders = _write_jobs(jobs, run_dir, guest_env)
        # The guest's /tmp is a fresh tmpfs; what the jobs need from under the host's /tmp (a
        # CI clone, a virtualenv) must stay visible through it, each at its own path.
        keep = "\n".join(kept_through_tmp(paths_the_jobs_need()))
        (run_dir / "vm.conf").write_text(
            f"SHARE_PATH={shlex.quote(str(run_dir))}\nCACHE_PATH={shlex.quote(str(self.cache_dir))}\n"
            f"KEEP_PATHS={shlex.quote(keep)}\n"
        )
        ready_file, done_file, failed_file = run_dir / "ready", run_dir / "done", run_dir / "init-failed"
        for stale in (ready_file, done_file, failed_file):
            stale.unlink(missing_ok=True)
        # Each job's own limit is kept by the guest; this bounds a guest that stopped keeping it.
        jobs_budget_s = sum(max(1, round(job.timeout_s)) + 10 for job in jobs)
        started = time.monotonic()
        ready_at = None
        with (run_dir / "qemu.log").open("wb") as qemu_log:
            process = subprocess.Popen(
                self.command_line(run_dir),
                stdin=subprocess.DEVNULL,
                stdout=qemu_log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=_set_parent_death_signal,
            )
            try:
                problem = None
                while process.poll() is None:
                    now = time.monotonic() - started
                    if ready_at is None and ready_file.exists():
                        ready_at = now
                    if ready_at is None and now > self.boot_timeout_s:
                        problem = f"the guest was not ready within {self.boot_timeout_s:.0f} s"
                        break
                    if ready_at is not None and now > ready_at + jobs_budget_s:
                        problem = f"the guest ran past its jobs' time budget ({jobs_budget_s} s)"
                        break
                    time.sleep(0.05)
            finally:
                _kill_group(process)
        wall_s = time.monotonic() - started
        console = _read(run_dir / "console.log")
        self.last_boot = Boot(
            wall_s=wall_s,
            ready_s=ready_at if ready_at is not None else float("nan"),
            guest_ready_uptime_s=float(_read(ready_file) or "nan"),
            console_log=console,
        )
        if problem is None and failed_file.exists():
            problem = f"the guest's init failed: {_read(failed_file).strip()}"
        if problem is None and not done_file.exists():
            problem = f"QEMU exited ({process.returncode}) before the guest finished its jobs"
        if problem is not None:
            raise VcanVMError(
                f"vcan VM: {problem} (run folder {run_dir})\n"
                f"--- QEMU ---\n{_read(run_dir / 'qemu.log')[-2000:]}\n--- console ---\n{console[-6000:]}"
            )
        results = {}
        for job, folder in zip(jobs, folders, strict=True):
            returncode = _read(folder / "returncode").strip()
            uptime = _read(folder / "uptime").split()
            if not returncode or len(uptime) != 2:
                raise VcanVMError(f"vcan VM: job {job.name!r} left no exit code (run folder {run_dir})")
            results[job.name] = Result(
                name=job.name,
                returncode=int(returncode),
                stdout=_read(folder / "stdout"),
                stderr=_read(folder / "stderr"),
                duration_s=float(uptime[1]) - float(uptime[0]),
                timed_out=(folder / "timed_out").exists(),
                where="vm",
            )
        return results


# --------------------------------------------------------------------------------------------
# One front door for the tests


class VcanRunner:
    """Runs jobs where vcan0 exists: ``mode`` "native" on this machine, "vm" in a fresh guest.

    ROVER_HIL_VCAN=native|vm forces one (a laptop with vcan0 can still try the VM); the default
    "auto" is native if vcan0 exists, else the VM."""

    def __init__(self, mode: str = "auto", vm: VcanVM | None = None) -> None:
        if mode not in ("auto", "native", "vm"):
            raise ValueError(f"mode must be auto, native or vm, not {mode!r}")
        if mode == "auto":
            mode = "native" if native_vcan_available() else "vm"
        if mode == "native" and not native_vcan_available():
            raise VcanVMError("native vcan was asked for, but this machine has no vcan0 interface")
        self.mode = mode
        self.vm: VcanVM | None = None
        if mode == "vm":
            self.vm = vm or VcanVM()

    @classmethod
    def from_environment(cls) -> VcanRunner:
        return cls(os.environ.get("ROVER_HIL_VCAN", "auto") or "auto")

    def batch(self, jobs: Sequence[Job], run_dir: Path | None = None) -> dict[str, Result]:
        """All jobs, in order, in one boot when in the VM. ``run_dir`` (kept) or a temporary folder
        (removed) is the share: ``$VCAN_RUN_DIR`` inside, at the same path as on the host."""
        if run_dir is None:
            with tempfile.TemporaryDirectory(prefix="rover-hil-vcan-") as scratch:
                return self.batch(jobs, Path(scratch))
        run_dir.mkdir(parents=True, exist_ok=True)
        run_dir = run_dir.resolve()
        if self.mode == "native":
            return run_natively(jobs, run_dir)
        return self.vm.run_batch(jobs, run_dir)

    def __call__(self, command: str, timeout_s: float, **job_options) -> Result:
        return self.batch([Job("command", command, timeout_s, **job_options)])["command"]


def run_in_vcan_vm(command: str, timeout_s: float, **job_options) -> Result:
    """One command in a freshly booted guest (a boot costs 3-7 s before the command starts)."""
    return VcanRunner("vm")(command, timeout_s, **job_options)


# --------------------------------------------------------------------------------------------
# Command line


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/vcan_vm/vm.py",
                                     description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="action", required=True)
    build_cmd = sub.add_parser("build", help=f"build (or reuse) the image under {BUILD_DIR}")
    build_cmd.add_argument("--refresh", action="store_true", help="download the packages apt offers now")
    run_cmd = sub.add_parser("run", help="run one shell command where vcan0 exists")
    run_cmd.add_argument("--timeout", type=float, default=300.0, help="seconds (default 300)")
    run_cmd.add_argument("--mode", choices=("auto", "native", "vm"), default="vm")
    run_cmd.add_argument("command", nargs=argparse.REMAINDER, help="after --: the command")
    args = parser.parse_args(argv)
    try:
        if args.action == "build":
            started = time.monotonic()
            image = build(refresh=args.refresh)
            print(json.dumps({**image.info, "seconds": round(time.monotonic() - started, 2)}, indent=2))
            return 0
        command = " ".join(args.command[1:] if args.command[:1] == ["--"] else args.command)
        if not command:
            parser.error("no command given")
        runner = VcanRunner(args.mode)
        result = runner(command, args.timeout, cwd=Path.cwd())
    except VcanVMError as exc:
        print(f"vcan-vm: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(result.stdout)
    sys.stderr.write(result.stderr)
    boot = runner.vm.last_boot if runner.vm is not None else None
    timing = f", ready after {boot.ready_s:.1f} s, {boot.wall_s:.1f} s in all" if boot else ""
    print(f"vcan-vm: {result.where}: exit {result.returncode}{' (timed out)' if result.timed_out else ''}, "
          f"{result.duration_s:.2f} s{timing}", file=sys.stderr)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
