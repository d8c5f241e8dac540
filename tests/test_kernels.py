"""The generated, compiled kernel against the numpy reference path."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_states, rel_err

from ftcollide.robot import kernels
from ftcollide.robot.dynamics import base_wrench_parts
from ftcollide.stages.compensate import CompensationOptions, predict


def test_polynomial_sincos_matches_libm_to_two_ulp():
    mod_src = kernels._SINCOS_SOURCE
    namespace: dict = {}
    exec("import numpy as np\nfrom numba import njit\nFASTMATH = {'nnan','ninf','nsz','arcp','contract','afn'}\n"
         + mod_src.replace("cache=True", "cache=False"), namespace)
    sincos = namespace["sincos"]
    x = np.concatenate([np.linspace(-50.0, 50.0, 200_001), [0.0, np.pi / 4, np.pi / 2, -np.pi, 3 * np.pi / 4]])
    s = np.array([sincos(v)[0] for v in x[::97]])
    c = np.array([sincos(v)[1] for v in x[::97]])
    assert np.abs(s - np.sin(x[::97])).max() <= 4.5e-16
    assert np.abs(c - np.cos(x[::97])).max() <= 4.5e-16


def test_kernel_agrees_with_reference_with_a_tilted_offset_sensor(aubo, offset_sensor):
    model = aubo.with_sensor(offset_sensor)
    q, dq, ddq = random_states(model, 5000, seed=8)
    g_fast, i_fast = kernels.base_wrench_fast(model, q, dq, ddq)
    g_ref, i_ref = base_wrench_parts(model, q, dq, ddq)
    assert rel_err(g_fast, g_ref) <= 1e-12
    assert rel_err(i_fast, i_ref) <= 1e-12


@pytest.mark.parametrize("n", [1, 63, 64, 65, 130])
def test_kernel_handles_partial_blocks(aubo, n):
    q, dq, ddq = random_states(aubo, n, seed=9)
    g_fast, i_fast = kernels.base_wrench_fast(aubo, q, dq, ddq)
    g_ref, i_ref = base_wrench_parts(aubo, q, dq, ddq)
    assert rel_err(g_fast + i_fast, g_ref + i_ref) <= 1e-12


def test_threaded_kernel_gives_the_single_thread_result(aubo):
    q, dq, ddq = random_states(aubo, 20_000, seed=10)
    one = kernels.base_wrench_fast(aubo, q, dq, ddq, threads=1)
    two = kernels.base_wrench_fast(aubo, q, dq, ddq, threads=2)
    # separately compiled code may contract multiply-adds differently: equal to round-off
    assert rel_err(two[0], one[0]) <= 1e-14
    assert rel_err(two[1], one[1]) <= 1e-14


def test_prismatic_models_fall_back_to_the_reference_path(branchy):
    assert not kernels.supports(branchy)
    q, dq, ddq = random_states(branchy, 10, seed=11)
    g, i = predict(branchy, q.T, dq.T, ddq.T, CompensationOptions())  # axis-major in and out
    g_ref, i_ref = base_wrench_parts(branchy, q, dq, ddq)
    np.testing.assert_array_equal((g + i).T, g_ref + i_ref)


def test_generated_source_is_cached_per_model(aubo, offset_sensor, tmp_path, monkeypatch):
    monkeypatch.setenv("COLLIDE_CACHE_DIR", str(tmp_path))
    kernels._load.cache_clear()
    kernels._MODULES.clear()
    kernels.kernel_module(aubo)
    kernels.kernel_module(aubo.with_sensor(offset_sensor))
    files = sorted(p.name for p in (tmp_path / "kernels").glob("collide_kernel_*.py"))
    assert len(files) == 2 and files[0] != files[1]
    kernels._load.cache_clear()
    kernels._MODULES.clear()


@pytest.mark.slow
def test_a_process_that_compiles_the_kernel_gets_the_bits_of_one_that_loads_it_from_the_cache(tmp_path):
    """The first run after an install must give the same bytes as every rerun."""
    import os
    import subprocess
    import sys

    from conftest import ROOT

    code = (f"import sys, hashlib; sys.path.insert(0, {str(ROOT)!r})\n"
            "import numpy as np\n"
            "from ftcollide.robot.load import load_model\n"
            "from ftcollide.robot.kernels import base_wrench_joint_major\n"
            f"m = load_model({str(ROOT / 'samples' / 'models' / 'aubo_i5.toml')!r})\n"
            "x = np.random.default_rng(0).uniform(-2, 2, (18, 4096))\n"
            "g, i = base_wrench_joint_major(m, x[:6], x[6:12], x[12:])\n"
            "print(hashlib.sha256(g.tobytes() + i.tobytes()).hexdigest())\n")
    env = dict(os.environ, COLLIDE_CACHE_DIR=str(tmp_path / "collide"), NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
            for _ in range(2)]
    assert len(list((tmp_path / "numba").rglob("*.nbi"))) >= 1  # the second run did load from the cache
    assert runs[0] == runs[1]
