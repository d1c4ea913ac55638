import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhf_opt import _persistent_jit as pj


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(pj, "_folder", lambda cache: tmp_path)
    return tmp_path


@dataclasses.dataclass(frozen=True)
class Box:
    x: jax.Array
    scale: float  # static: part of the pytree structure


jax.tree_util.register_dataclass(Box, data_fields=["x"], meta_fields=["scale"])


def _counting(traces):
    def f(box, y, power):
        traces.append(1)  # runs only when traced
        return {"out": jnp.sin(box.x) * box.scale + y**power, "sum": jnp.sum(y)}

    return f


def test_a_new_process_loads_the_program_instead_of_tracing_it(folder):
    traces = []
    box, y = Box(jnp.linspace(0, 1, 5), 2.0), np.arange(5.0)
    first = pj.persistent_jit(_counting(traces), static_argnames="power")(box, y, power=2)
    assert len(traces) == 1 and len(list(folder.glob("*.exported"))) == 1
    # a fresh wrapper of the same code (what a new process has) reads the file: no trace
    again = pj.persistent_jit(_counting(traces), static_argnames="power")(box, y, power=2)
    assert len(traces) == 1
    plain = jax.jit(_counting([]), static_argnames="power")(box, y, power=2)
    for k in plain:
        np.testing.assert_array_equal(np.asarray(first[k]), np.asarray(plain[k]))
        np.testing.assert_array_equal(np.asarray(again[k]), np.asarray(plain[k]))


def test_static_arguments_structure_and_shapes_each_get_their_program(folder):
    traces = []
    f = pj.persistent_jit(_counting(traces), static_argnames="power")
    y = np.arange(5.0)
    a = f(Box(jnp.ones(5), 2.0), y, power=2)["out"]
    b = f(Box(jnp.ones(5), 3.0), y, power=2)["out"]  # another static field in the pytree
    c = f(Box(jnp.ones(5), 2.0), y, power=3)["out"]  # another static argument
    d = f(Box(jnp.ones(4), 2.0), y[:4], power=2)["out"]  # other shapes
    assert len(traces) == 4 and len(list(folder.glob("*.exported"))) == 4
    np.testing.assert_allclose(b - a, np.sin(1.0))
    np.testing.assert_allclose(c - a, y**3 - y**2)
    assert d.shape == (4,)


def test_a_damaged_file_is_traced_again(folder):
    traces = []
    args = (Box(jnp.ones(3), 1.0), np.ones(3))
    want = np.asarray(pj.persistent_jit(_counting(traces), static_argnames="power")(*args, power=2)["out"])
    (path,) = folder.glob("*.exported")
    path.write_bytes(path.read_bytes()[:50])
    got = pj.persistent_jit(_counting(traces), static_argnames="power")(*args, power=2)["out"]
    assert len(traces) == 2
    np.testing.assert_array_equal(np.asarray(got), want)


def test_without_a_compilation_cache_it_is_plain_jit(tmp_path, monkeypatch):
    monkeypatch.setattr(pj, "_folder", lambda cache: None)
    traces = []
    f = pj.persistent_jit(_counting(traces), static_argnames="power")
    f(Box(jnp.ones(3), 1.0), np.ones(3), power=2)
    f(Box(jnp.ones(3), 1.0), np.ones(3), power=2)
    assert len(traces) == 1 and not list(tmp_path.iterdir())


def test_inside_another_trace_and_under_grad(folder):
    f = pj.persistent_jit(lambda x: jnp.sum(jnp.sin(x) ** 2))
    x = jnp.linspace(0, 1, 4)
    np.testing.assert_allclose(jax.jit(jax.grad(f))(x), np.sin(2 * np.asarray(x)), rtol=1e-12)


def test_its_own_outputs_do_not_compile_it_again(folder):
    compiles = []

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(kw.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    step = pj.persistent_jit(lambda x: x * 0.5 + 1.0)
    x = np.ones(7)  # from NumPy: uncommitted
    for _ in range(3):
        x = step(x)  # the outputs are committed to the first device
    assert compiles.count("jit(call)") == 1
    np.testing.assert_allclose(np.asarray(x), np.full(7, 1.875))


def test_the_folder_keeps_its_size_cap(folder, monkeypatch):
    monkeypatch.setattr(pj, "MAX_BYTES", 1)
    f = pj.persistent_jit(lambda x: x + 1)
    for n in range(1, 4):
        f(np.ones(n))
    assert len(list(folder.glob("*.exported"))) == 1  # only the newest stays


def test_a_program_that_cannot_be_exported_runs_as_plain_jit_and_is_looked_up_once(folder, monkeypatch):
    def f(x):  # a host callback has no serialization guarantee: jax.export refuses it
        return jax.pure_callback(np.sin, jax.ShapeDtypeStruct(x.shape, x.dtype), x) * 2.0

    g = pj.persistent_jit(f)
    loads = []
    load = g._load
    monkeypatch.setattr(g, "_load", lambda *a: loads.append(1) or load(*a))
    x = np.linspace(0.0, 1.0, 4)
    for _ in range(3):
        np.testing.assert_allclose(np.asarray(g(x)), 2.0 * np.sin(x))
    assert len(loads) == 1 and not list(folder.glob("*.exported"))
