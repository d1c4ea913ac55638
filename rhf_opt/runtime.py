"""Process set-up for entry points (the CLI, benchmark scripts, sweep workers): importing
rhf_opt changes nothing; :func:`configure` does it all, and must run before JAX is imported.

XLA's CPU backend maps small broadcast-and-sum reductions to XNNPACK ("ynn") fusions, which on
the batch-last rollout loop measured about 4x slower than XLA's own loop fusions (2 cores,
256 x 5 agents x 4000 steps). ``configure()`` turns that fusion off and enables float64, and must
run before JAX creates its CPU client (i.e. before the first JAX computation).

It also points JAX's persistent compilation cache at a directory of the user's (see
:func:`compilation_cache_dir`): most of a first ``rhf-opt optimize`` is XLA compiling the
rollout, its gradient and the batched scorers for the mission's shape, and a rerun on a mission
of the same shape (another weight, another forest of the same size) loads them instead
(paper_sim3d: 43 -> 16 s).

It sets XLA's C++ log level (``TF_CPP_MIN_LOG_LEVEL=3`` unless the user chose one): XLA:CPU logs
an error for every executable loaded from the cache (its tuning pseudo-features, such as
+prefer-no-gather, are not among the host CPU's features, on the same machine), and the level is
read once, when jaxlib loads.

It also sets glibc's malloc thresholds (:func:`tune_malloc`): XLA:CPU allocates each call's
temporaries afresh, aligned, and for such blocks glibc's adaptive threshold never lifts, so a
3.5 MB block was mapped, page-faulted in and unmapped on every call of a single rollout.

``configure(threads=1)`` suits a process that runs one rollout at a time in a loop of its own
(see :func:`configure`).
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import hashlib
import importlib.util
import mmap
import os
import platform
import sys
import warnings

YNN_OFF = "--xla_cpu_experimental_ynn_fusion_type="
#: Compile a while loop whose state fits in this many bytes as one kernel instead of one call per
#: op per step (an XLA:CPU backend option): the rollout's scan step measured 18% faster (the value
#: and gradient of the 50-drone lattice, 118 -> 97 ms), results unchanged.
SMALL_LOOP = "xla_cpu_small_while_loop_byte_threshold=1000000000"
#: The XLA flag that splits the host CPU into several devices.
HOST_DEVICES = "--xla_force_host_platform_device_count"
#: The environment variable that sizes XLA's CPU thread pools (read when its CPU client starts;
#: the intra-op pool gets the larger of it and the device count).
XLA_THREADS_ENV = "NPROC"
#: Environment variable naming the compilation cache's directory, or ``off`` for none.
CACHE_ENV = "RHF_OPT_COMPILATION_CACHE"
#: The cache's size cap; the least recently used entries go first (a mission shape takes ~1.5 MB).
CACHE_MAX_BYTES = 2 * 1024**3
#: Environment variable that leaves the C library's allocator alone when ``off``.
MALLOC_ENV = "RHF_OPT_MALLOC_TUNING"
_OFF = ("", "0", "off", "no", "false")


def xla_knows(option: str) -> bool | None:
    """Whether jaxlib's XLA library names ``option`` (None when the library is not found).

    A backend option XLA does not know is ignored without a word (an unknown XLA_FLAGS flag, by
    contrast, stops the process), so :func:`configure` looks the name up in the library."""
    spec = importlib.util.find_spec("jaxlib")
    if spec is None or not spec.submodule_search_locations:
        return None
    libraries = [p for d in spec.submodule_search_locations for p in glob.glob(os.path.join(d, "*.so*"))]
    if not libraries:
        return None
    needle = option.encode()
    for path in sorted(libraries, key=os.path.getsize, reverse=True):  # the XLA library is the big one
        with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
            if m.find(needle) >= 0:
                return True
    return False


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity set where the OS reports one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def compilation_cache_dir() -> str | None:
    """The compilation cache's directory: ``$RHF_OPT_COMPILATION_CACHE`` when set (``off``, ``0``
    or empty: no cache), else ``$XDG_CACHE_HOME/rhf-opt/jax`` (``~/.cache/rhf-opt/jax``), in
    either case in a subdirectory for this CPU's instruction sets: XLA:CPU compiles for the host
    it runs on, and an executable loaded on a CPU without its instructions (a home directory
    shared by a cluster's nodes) would crash. Deleting it is always safe: entries are recompiled
    on demand."""
    value = os.environ.get(CACHE_ENV)
    if value is not None and value.strip().lower() in _OFF:
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    root = os.path.expanduser(value) if value is not None else os.path.join(base, "rhf-opt", "jax")
    return os.path.join(root, _machine())


def _machine() -> str:
    """A name for this CPU type: its architecture and a digest of its feature flags."""
    flags = ""
    with contextlib.suppress(OSError):
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith(("flags", "Features"))), "")
    features = " ".join(sorted(flags.split(":", 1)[-1].split())) or platform.processor()
    return f"{platform.machine() or 'cpu'}-{hashlib.sha256(features.encode()).hexdigest()[:12]}"


def on_glibc() -> bool:
    """Whether this process runs on glibc (False on musl, macOS and Windows)."""
    try:
        return (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc")
    except (AttributeError, ValueError, OSError):  # no confstr (Windows), no such name (macOS, musl)
        return False


def tune_malloc() -> bool:
    """Make glibc's malloc keep freed blocks of up to 32 MB for reuse; True when it took effect.

    XLA:CPU allocates a call's temporaries (one aligned block per executable) when the call
    starts and frees them when it ends. glibc serves a block above its mmap threshold (128 kB at
    first) with a fresh mapping, and lifts the threshold to the size of a freed mapping, but an
    aligned request asks for more than the freed block's size, so it is mapped again each time:
    a forward rollout of the bench mission page-faulted its 3.5 MB in on every call (870 faults,
    about 1 ms of 4.5). With a fixed 32 MB threshold (glibc's largest), a 256 MB trim threshold
    and a 64 MB top pad, the block stays in the heap between calls (4.5 -> 3.5 ms, alternating
    processes). The process may keep up to about 300 MB freed but unreturned to the system.
    Does nothing (False) with another C library or with ``RHF_OPT_MALLOC_TUNING=off``."""
    if os.environ.get(MALLOC_ENV, "on").strip().lower() in _OFF or not on_glibc():
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError):  # no symbol table to search, no such symbol
        return False
    m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3  # <malloc.h>
    settings = (
        (m_mmap_threshold, 4 * 1024**2 * ctypes.sizeof(ctypes.c_long)),
        (m_trim_threshold, 256 * 1024**2),
        (m_top_pad, 64 * 1024**2),
    )
    return all([mallopt(option, value) == 1 for option, value in settings])


def configure(*, x64: bool = True, threads: int | None = None) -> None:
    """Set XLA_FLAGS (unless the user already chose a ynn setting, backend options or a host
    device count), JAX's float64 mode and its persistent compilation cache (unless
    ``JAX_COMPILATION_CACHE_DIR`` already names one; see :func:`compilation_cache_dir`); warn
    when this jaxlib's XLA no longer knows the small-loop option or the cache cannot be made.

    By default the CPU is split into one XLA device per usable core (``HOST_DEVICES``): batched
    evaluation shards its batch over the local devices, and one loop per core measured 1.4-1.6x
    the throughput of one loop whose operations are split over the cores (B = 256 forward and
    gradient, 2 cores); a single rollout runs on the first device. GPUs, when JAX uses them,
    are unaffected. It also calls :func:`tune_malloc`.

    ``threads=k`` gives XLA:CPU k devices and k intra-op threads instead (``NPROC=k``; with
    several devices the pool never has fewer threads than devices). ``threads=1`` suits a
    process that runs one rollout at a time, in a loop of its own: with a second thread in the
    pool, XLA hands the rollout's small kernels, or halves of them, between threads, which costs
    little when the machine is idle and much when it is busy. The bench mission's single rollout
    (2 cores, alternating processes) measured forward 3.2-3.6 -> 2.3-2.7 ms and value and gradient
    8.7-11.0 -> 7.5-8.3 ms in slow windows, and 2.6 -> 2.8-2.9 ms and 7.0-10.0 -> 7.4-8.1 ms in
    fast ones: not always faster. Batches then use one core, and
    ``rhf-opt optimize``, which runs its fits two at a time and scores batches on every device,
    measured slower with it (paper_sim3d 13.0 -> 14.7 s), so the CLI keeps the default.
    Raises ValueError when ``threads`` is not a positive integer or disagrees with a device
    count or ``NPROC`` the user already set. Like the flags, it takes effect only before JAX
    creates its CPU client, and the log level only before JAX is imported."""
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"configure: threads must be a positive integer or None, got {threads!r}")
    if "jaxlib" in sys.modules and "TF_CPP_MIN_LOG_LEVEL" not in os.environ:
        warnings.warn(
            "rhf_opt.runtime.configure() runs after JAX was imported: XLA's flags and log level may "
            "not take effect (call it first)",
            stacklevel=2,
        )
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    tune_malloc()
    flags = os.environ.get("XLA_FLAGS", "")
    if "ynn_fusion_type" not in flags:
        flags = f"{flags} {YNN_OFF}".strip()
    if threads is not None:
        chosen = {HOST_DEVICES: _flag_value(flags, HOST_DEVICES), XLA_THREADS_ENV: os.environ.get(XLA_THREADS_ENV)}
        for name, value in chosen.items():
            if value is not None and value.strip() != str(threads):
                raise ValueError(f"configure: threads={threads} but {name} is already set to {value.strip()!r}")
        os.environ[XLA_THREADS_ENV] = str(threads)
    if HOST_DEVICES not in flags:
        flags = f"{flags} {HOST_DEVICES}={threads or usable_cores()}"
    if "xla_backend_extra_options" not in flags:
        flags = f"{flags} --xla_backend_extra_options={SMALL_LOOP}"
        option = SMALL_LOOP.split("=")[0]
        if xla_knows(option) is False:
            warnings.warn(
                f"this jaxlib's XLA does not know the backend option {option}: the rollout's loop "
                "runs one call per operation per step (slower; results unchanged)",
                stacklevel=2,
            )
    os.environ["XLA_FLAGS"] = flags
    import jax

    jax.config.update("jax_enable_x64", x64)
    cache = None if os.environ.get("JAX_COMPILATION_CACHE_DIR") else compilation_cache_dir()
    if cache is not None:
        try:
            os.makedirs(cache, exist_ok=True)
        except OSError as e:
            warnings.warn(
                f"no compilation cache ({CACHE_ENV} to choose a directory, 'off' for none): {e}", stacklevel=2
            )
            return
        jax.config.update("jax_compilation_cache_dir", cache)
        # every program, however quick to compile: a fresh process otherwise compiles ~75 small
        # ones again (1.2 s of paper_sim3d's beam search) where loading them takes 0.3 s
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        if importlib.util.find_spec("filelock") is not None:  # JAX's size cap locks the directory with it
            jax.config.update("jax_compilation_cache_max_size", CACHE_MAX_BYTES)


def _flag_value(flags: str, name: str) -> str | None:
    """The value of ``name=value`` in an XLA_FLAGS string (the last one given), or None."""
    values = [f.split("=", 1)[1] for f in flags.split() if f.startswith(f"{name}=")]
    return values[-1] if values else None
