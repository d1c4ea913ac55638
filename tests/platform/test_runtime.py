import os
import subprocess
import sys

import pytest

from rhf_opt import runtime

_DEVICES_AND_POOL = """
import os, jax
from rhf_opt import runtime
runtime.configure(threads={threads})
jax.devices()  # the CPU client, with its thread pools
pool = sum("XLAEigen" in open(f"/proc/self/task/{{t}}/comm").read() for t in os.listdir("/proc/self/task"))
print(len(jax.devices()), pool, runtime.usable_cores())
"""


def _devices_and_pool(threads):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", runtime.XLA_THREADS_ENV)}
    res = subprocess.run(
        [sys.executable, "-c", _DEVICES_AND_POOL.format(threads=threads)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return [int(x) for x in res.stdout.split()]


_ALIGNED_CYCLES = """
import ctypes, resource, sys
from rhf_opt import runtime
print(runtime.tune_malloc())
libc = ctypes.CDLL(None)
libc.posix_memalign.argtypes = [ctypes.POINTER(ctypes.c_void_p), ctypes.c_size_t, ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
size = 4 << 20
def cycle():  # what XLA:CPU does with a call's temporaries: an aligned block, written, freed
    p = ctypes.c_void_p()
    assert libc.posix_memalign(ctypes.byref(p), 4096, size) == 0
    ctypes.memset(p, 1, size)
    libc.free(p)
cycle(); cycle()
shares = []
for _ in range(3):  # the fewest of three rounds: pages fault now and then for reasons outside malloc
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(10):
        cycle()
    shares.append((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10 / (size / 4096))
print(min(shares))
"""


def test_the_small_loop_backend_option_is_known_to_this_xla():
    assert runtime.xla_knows(runtime.SMALL_LOOP.split("=")[0]) is True  # else configure() warns
    assert runtime.xla_knows("xla_cpu_no_such_option_anywhere_" + "x" * 8) is False


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts XLA's threads in /proc")
def test_configure_splits_the_cpu_into_one_device_per_core_or_into_the_threads_asked_for():
    devices, pool, cores = _devices_and_pool(None)
    assert devices == cores and pool >= cores
    devices, pool, cores = _devices_and_pool(1)
    assert (devices, pool) == (1, 1)  # one intra-op thread: a single rollout's kernels stay on it


def test_configure_refuses_threads_that_disagree_with_the_users_settings(monkeypatch):
    for bad in (0, -2, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads must be a positive integer"):
            runtime.configure(threads=bad)
    monkeypatch.setenv("XLA_FLAGS", f"{runtime.HOST_DEVICES}=2")
    with pytest.raises(ValueError, match=r"threads=1 but --xla_force_host_platform_device_count is already set to '2'"):
        runtime.configure(threads=1)
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv(runtime.XLA_THREADS_ENV, "4")
    with pytest.raises(ValueError, match="threads=1 but NPROC is already set to '4'"):
        runtime.configure(threads=1)


def test_the_compilation_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    for off in ("off", "0", "", "False"):
        monkeypatch.setenv(runtime.CACHE_ENV, off)
        assert runtime.compilation_cache_dir() is None
    monkeypatch.setenv(runtime.CACHE_ENV, str(tmp_path / "mine"))
    chosen = runtime.compilation_cache_dir()
    assert os.path.dirname(chosen) == str(tmp_path / "mine")  # in a subdirectory per CPU type
    monkeypatch.delenv(runtime.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert runtime.compilation_cache_dir() == os.path.join(tmp_path, "xdg", "rhf-opt", "jax", os.path.basename(chosen))


def test_a_second_process_loads_its_compilations_from_the_cache_quietly(tmp_path):
    # the CLI's set-up (runtime.configure) keeps compiled programs on disk for the next run_rollout, and
    # XLA's error notice on each load (tuning pseudo-features, same machine) stays off stderr
    code = (
        "from rhf_opt import runtime; runtime.configure()\nimport jax, jax.numpy as jnp\n"
        "print(float(jax.jit(lambda x: jnp.sin(x).sum())(jnp.ones(3))))\n"
    )
    drop = ("JAX_COMPILATION_CACHE_DIR", "TF_CPP_MIN_LOG_LEVEL")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update({"RHF_OPT_COMPILATION_CACHE": str(tmp_path), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"})
    runs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
        for _ in range(2)
    ]
    for res in runs:
        assert res.returncode == 0, res.stderr[-3000:]
        assert "cpu_aot_loader" not in res.stderr, res.stderr[-3000:]
    assert runs[0].stdout == runs[1].stdout
    (machine,) = os.listdir(tmp_path)
    assert any(f.endswith("-cache") for f in os.listdir(tmp_path / machine))


@pytest.mark.skipif(not runtime.on_glibc(), reason="the malloc tuning is for glibc")
def test_tuned_malloc_reuses_a_freed_aligned_block_instead_of_faulting_it_in_again():
    def pages_faulted_per_cycle(setting):
        env = dict(os.environ, RHF_OPT_MALLOC_TUNING=setting)
        res = subprocess.run(
            [sys.executable, "-c", _ALIGNED_CYCLES], capture_output=True, text=True, env=env, timeout=120
        )
        assert res.returncode == 0, res.stderr[-3000:]
        took, share = res.stdout.split()
        return took, float(share)

    took, tuned = pages_faulted_per_cycle("on")
    assert took == "True" and tuned < 0.05, (took, tuned)
    took, untuned = pages_faulted_per_cycle("off")
    assert took == "False", took
    # glibc's own adaptive threshold maps such a block afresh each time: every page faults again
    assert untuned > 0.5, untuned
