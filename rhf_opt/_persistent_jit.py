"""``jax.jit`` whose traced program outlives the process.

JAX's persistent compilation cache keeps XLA's compiled executables, but every new process still
traces and lowers each function before it can look one up: for ``rhf-opt optimize
problems/paper_sim3d.toml`` with a warm cache that was 10 s of tracing and 5 s of lowering across
its threads (all of it Python, under one interpreter lock) in a 28 s run. :func:`persistent_jit`
keeps the lowered program too, as a serialized :mod:`jax.export` artifact in a folder beside the
compilation cache, keyed by the call's signature (the static arguments, the pytree structure with
its static metadata, each leaf's shape and dtype) and by a fingerprint of the code that traces it
(this package's source, the versions of JAX, jaxlib, NumPy and optax, the configuration that
changes a trace). A later process loads it in milliseconds; compiling it is then a cache hit.

Every call, a first one included, runs the exported program, so a result does not depend on
whether the artifact was found: the same inputs give the same bits. Without a persistent
compilation cache (``jax_compilation_cache_dir`` unset: a library user who did not call
:func:`rhf_opt.runtime.configure`, or ``RHF_OPT_COMPILATION_CACHE=off``) nothing is written and
the function is plain ``jax.jit``, as it is for a program :mod:`jax.export` cannot serialize.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import inspect
import logging
import os
import pickle
import tempfile
import threading
from importlib import metadata
from pathlib import Path

import jax
import numpy as np

#: The artifacts' folder, inside the compilation cache's directory.
FOLDER = "rhf-opt-exported"
#: The folder's size cap: the least recently used artifacts go first (a mission shape's are
#: about 1 MB).
MAX_BYTES = 256 * 1024**2
#: The signatures one function keeps loaded in memory (JAX's own caches hold the executables).
MAX_LOADED = 64
_log = logging.getLogger(__name__)
#: A signature not looked up yet (None in the loaded table: one that cannot be exported).
_UNSEEN = object()

#: Configuration that changes what a trace produces.
_TRACE_CONFIG = ("jax_enable_x64", "jax_default_matmul_precision", "jax_numpy_dtype_promotion")


@functools.cache
def _code_fingerprint() -> str:
    """A digest of this package's source and of the libraries whose code a trace runs."""
    h = hashlib.sha256()
    root = Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    for dist in ("jax", "jaxlib", "numpy", "optax"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            h.update(f"{dist}=={metadata.version(dist)}".encode())
    return h.hexdigest()


@functools.lru_cache(maxsize=8)
def _folder(cache: str | None) -> Path | None:
    """The artifacts' folder for the compilation cache's directory ``cache`` (None: no cache)."""
    return Path(cache) / FOLDER if cache else None


def _aval(x) -> tuple:
    """What a leaf's program depends on: shape, dtype and weak type (arrays read directly: it is
    on the hot path)."""
    if isinstance(x, np.ndarray):
        return (x.shape, x.dtype, False)
    if isinstance(x, jax.Array):
        return (x.shape, x.dtype, x.weak_type)
    a = jax.typeof(x)  # Python and NumPy scalars
    return (a.shape, a.dtype, a.weak_type)


def args_of(parameters: tuple[str, ...], static: dict, dynamic) -> list:
    """The positional arguments: each parameter's static value, or the next dynamic one."""
    rest = iter(dynamic)
    return [static[name] if name in static else next(rest) for name in parameters]


class _Jit:
    """What :func:`persistent_jit` returns: call it as the function it wraps."""

    def __init__(self, fun, static_argnames: tuple[str, ...]):
        self._fun = fun
        self._static = static_argnames
        self._signature = inspect.signature(fun)
        self._parameters = tuple(self._signature.parameters)
        kinds = {p.kind for p in self._signature.parameters.values()}
        if kinds - {inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.POSITIONAL_ONLY}:
            raise TypeError(
                f"persistent_jit: {fun!r} may only have plain parameters (no *args, **kwargs or keyword-only)"
            )
        self._plain = jax.jit(fun, static_argnames=static_argnames)
        code = getattr(inspect.unwrap(fun), "__code__", None)
        where = f":{code.co_firstlineno}" if code is not None else ""  # two lambdas of a module differ
        self._name = f"{getattr(fun, '__module__', '')}.{getattr(fun, '__qualname__', repr(fun))}{where}"
        self._loaded: dict = {}
        self._locks: dict = {}
        self._lock = threading.Lock()
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        folder = _folder(jax.config.jax_compilation_cache_dir)
        if folder is None:
            return self._plain(*args, **kwargs)
        if kwargs or self._static or len(args) != len(self._parameters):
            bound = self._signature.bind(*args, **kwargs)
            bound.apply_defaults()
            static = tuple((k, bound.arguments[k]) for k in self._static)
            args = tuple(v for k, v in bound.arguments.items() if k not in self._static)
        else:  # the common call, every argument by position: no binding (it is on the hot path)
            static = ()
        leaves, tree = jax.tree_util.tree_flatten(args)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):  # inside another trace: inlined anyway
            return self._plain(*args_of(self._parameters, dict(static), args))
        key = (static, tree, tuple(map(_aval, leaves)), tuple(getattr(jax.config, name) for name in _TRACE_CONFIG))
        entry = self._loaded.get(key, _UNSEEN)
        if entry is _UNSEEN:
            entry = self._load(folder, key, dict(static), tree)
        if entry is None:  # not exportable (remembered as None): plain jit
            return self._plain(*args_of(self._parameters, dict(static), args))
        call, out_tree = entry
        return jax.tree_util.tree_unflatten(out_tree, call(*leaves))

    def lower(self, *args, **kwargs):
        """``jax.jit(fun).lower(...)``: the program, lowered as plain jit would (to inspect it)."""
        return self._plain.lower(*args, **kwargs)

    def _cache_size(self) -> int:
        """How many programs it has compiled (as ``jax.jit``'s): one per signature."""
        return self._plain._cache_size() + sum(call._cache_size() for call, _ in filter(None, self._loaded.values()))

    def _load(self, folder: Path, key, static: dict, tree):
        with self._lock:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:  # one thread traces a new signature; the others wait for it
            if key in self._loaded:
                return self._loaded[key]
            text = "\n".join([_code_fingerprint(), self._name, repr(key[0]), str(tree), repr(key[2]), repr(key[3])])
            path = folder / f"{hashlib.sha256(text.encode()).hexdigest()}.exported"
            entry = _read(path, tree) or self._export(path, key[2], static, tree)
            if len(self._loaded) >= MAX_LOADED:
                self._loaded.pop(next(iter(self._loaded)))
            self._loaded[key] = entry
            return entry

    def _export(self, path: Path, avals, static: dict, tree):
        out_trees = []

        def flat(*leaves):
            out = self._fun(*args_of(self._parameters, static, jax.tree_util.tree_unflatten(tree, leaves)))
            leaves_out, out_tree = jax.tree_util.tree_flatten(out)
            out_trees.append(out_tree)
            return leaves_out

        specs = [jax.ShapeDtypeStruct(shape, dtype, weak_type=weak) for shape, dtype, weak in avals]
        try:
            exported = jax.export.export(jax.jit(flat))(*specs)
            blob = exported.serialize()
        except Exception as e:  # noqa: BLE001 - e.g. a custom call without a stability guarantee
            _log.debug("%s: not exported (%s: %s); plain jax.jit", self._name, type(e).__name__, e)
            return None
        _write(path, pickle.dumps({"in": tree, "out": out_trees[-1], "exported": bytes(blob)}))
        return _compiled(exported), out_trees[-1]


def _read(path: Path, tree):
    """The loaded artifact at ``path`` for inputs of structure ``tree``, or None."""
    try:
        with open(path, "rb") as f:
            saved = pickle.load(f)
        if saved["in"] != tree:  # a digest collision, however unlikely, is not a wrong program
            return None
        exported = jax.export.deserialize(bytearray(saved["exported"]))
        os.utime(path)  # least recently used goes first
    except Exception:  # noqa: BLE001 - absent, partly written or from an incompatible version
        return None
    return _compiled(exported), saved["out"]


def _compiled(exported):
    """The exported program as a jitted callable. A single-device program takes its inputs on the
    first device, committed or not: its outputs are committed, and a jit that lets the inputs
    choose would lower and compile it twice, once for inputs from NumPy and once for its own
    outputs."""
    if exported.nr_devices == 1:
        return jax.jit(exported.call, in_shardings=jax.sharding.SingleDeviceSharding(jax.devices()[0]))
    return jax.jit(exported.call)


def _write(path: Path, data: bytes) -> None:
    """Write atomically (a concurrent reader sees the old file or the new one), then keep the
    folder within :data:`MAX_BYTES`; a full or read-only disk only costs the next process a trace."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        return
    with contextlib.suppress(OSError):  # another process may be evicting too
        files = sorted(path.parent.glob("*.exported"), key=lambda p: p.stat().st_mtime)
        total = sum(p.stat().st_size for p in files)
        for old in files[:-1]:  # never the one just written
            if total <= MAX_BYTES:
                break
            total -= old.stat().st_size
            old.unlink()


def persistent_jit(fun=None, *, static_argnames: str | tuple[str, ...] = ()):
    """``jax.jit(fun, static_argnames=...)`` whose traced and lowered program persists across
    processes (see the module doc). Static arguments must be hashable and have a ``repr`` that
    determines them; use as ``persistent_jit(f)`` or ``@functools.partial(persistent_jit,
    static_argnames=...)``."""
    names = (static_argnames,) if isinstance(static_argnames, str) else tuple(static_argnames)
    if fun is None:
        return functools.partial(persistent_jit, static_argnames=names)
    return _Jit(fun, names)
