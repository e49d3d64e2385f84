"""The loop's compiled kernels (console._jit; the master's, the slave servos', the stage's forward and
inverse kinematics): the numbers of their Python source, state arrays that never change under a reader,
bad input refused with nothing changed, a cache that follows the sources."""

from __future__ import annotations

import json
import math
import os
import pathlib
import pickle
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from console import _jit
from console.devices import master_kernel as mk
from console.devices import servo_kernel as sk
from console.devices.master_arm import MasterArm
from console.kinematics.se3 import exp_so3

DT = 1e-3
ROOT = Path(__file__).resolve().parents[2]

_TRAJECTORY = """
import json, math, sys
import numpy as np
from console.kinematics.se3 import exp_so3
from console.devices.master_arm import MasterArm
arm = MasterArm()
home_p, home_R = arm.position_m.copy(), arm.rotation.copy()
for k in range(300):
    t = k * 1e-3
    target_p = home_p + 0.03 * np.array([math.sin(3 * t), math.cos(2 * t) - 1, -math.sin(t)])
    target_R = home_R @ exp_so3([0.4 * math.sin(2 * t), 0.2, -0.3 * t])
    f_dev = np.array([6.0 * math.sin(5 * t), -1.0, 9.0 * math.cos(t)])
    arm.step(target_p, target_R, f_dev, 0.01, 1e-3)
from console.devices.slave_arm import SlaveArm
T = np.eye(4)
T[:3, 3] = [0.0, 0.0, 0.1]
slave = SlaveArm(1e-3, T.copy())
for k in range(1500):
    if k % 100 == 0:  # a new tool pose every 0.1 s: inverse kinematics, servos and stage solve all move
        T[:3, 3] = [0.02 * math.sin(k), -0.01 * math.cos(k), 0.12 + 0.01 * math.sin(2 * k)]
        slave.solve(T, 0.004)
        slave.apply(np.array(slave.actuators_setpoint))
    slave.step()
values = (*arm._x, *slave._servo_x, *slave.T_measured.ravel(), *slave.actuators_setpoint)
print(json.dumps([float(v).hex() for v in values]))
"""


def _python(script: str, drop: tuple[str, ...] = (), **env: str) -> str:
    """``script`` in a fresh interpreter with the repository on its path and ``env`` (less ``drop``); its
    standard output."""
    full = {k: v for k, v in os.environ.items() if k not in drop}
    full.update(PYTHONPATH=str(ROOT), **env)
    out = subprocess.run(
        [sys.executable, "-c", script], env=full, capture_output=True, text=True, timeout=120, check=True
    )
    return out.stdout


def _trajectory(disable_jit: bool) -> list[str]:
    return json.loads(_python(_TRAJECTORY, NUMBA_DISABLE_JIT="1" if disable_jit else "0"))


@pytest.mark.slow
def test_the_compiled_kernels_give_the_numbers_of_their_python_source():
    """No fastmath, and no function whose C library version differs from CPython's (hypot does): 300 steps
    of the master (motors saturating) and 1500 of the slave (15 tool poses: inverse kinematics, servos, the
    stage's Newton solve), compiled and uncompiled, agree to the last bit."""
    compiled, python = _trajectory(False), _trajectory(True)
    assert compiled == python
    assert any(float.fromhex(v) == 1.0 for v in compiled[mk.SATURATED : mk.LHS])  # the motors saturated
    servo = [float.fromhex(v) for v in compiled[mk.STATE_SIZE : mk.STATE_SIZE + sk.STATE_SIZE]]
    assert all(v != 0.0 for v in servo[sk.INTEGRAL : sk.DERIVATIVE])  # every PID integrated an error


def test_published_arrays_never_change_under_their_reader():
    arm = MasterArm()
    views = (arm.state.q_si, arm.state.qd_si, arm.T_base_handle, arm.J_b, arm.position_m, arm.rotation,
             arm.saturated, arm.hand_force_base_n)  # fmt: skip
    before = [v.copy() for v in views]
    velocity = arm.velocity_m_per_s()
    for _ in range(20):
        arm.step(arm.position_m + 0.01, arm.rotation @ exp_so3([0.0, 0.1, 0.0]), np.ones(3), 0.01, DT)
    for v, b in zip(views, before, strict=True):
        np.testing.assert_array_equal(v, b)
    assert not np.array_equal(arm.state.q_si, before[0])  # it moved
    velocity[:] = 1e3  # a copy: writing into it does not reach the arm
    assert np.all(np.abs(arm.velocity_m_per_s()) < 10.0)


def test_a_step_to_non_finite_joints_raises_and_changes_nothing():
    arm = MasterArm()
    arm.step(arm.position_m + 0.01, arm.rotation, np.zeros(3), 0.0, DT)
    x = arm._x.copy()
    with pytest.raises(ValueError, match="master joints"):
        arm.step(arm.position_m, arm.rotation, np.array([math.inf, 0.0, 0.0]), 0.0, DT)
    np.testing.assert_array_equal(arm._x, x)
    with pytest.raises(ValueError, match="shape"):
        arm.step(arm.position_m[:2], arm.rotation, np.zeros(3), 0.0, DT)
    np.testing.assert_array_equal(arm._x, x)


def test_the_cache_directory_follows_the_sources(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    first = _jit.sources_digest(pkg)
    assert _jit.sources_digest(pkg) == first
    (pkg / "sub" / "b.py").write_text("y = 3\n")  # a file a kernel calls into changes: a new directory
    assert _jit.sources_digest(pkg) != first
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    d = _jit.cache_dir()
    assert d.parent == tmp_path / "cache" / "telesurgery-console" / "numba"
    assert d.name == _jit.sources_digest() and d.is_dir()


def test_an_unwritable_cache_home_falls_back_to_a_private_temporary_directory(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # mkdir under a file fails, even for root
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(_jit.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    d = _jit.cache_dir()
    assert d.parent == tmp_path / "tmp" / f"telesurgery-console-{os.getuid()}"
    assert d.name == _jit.sources_digest() and d.is_dir()
    assert d.parent.stat().st_mode & 0o777 == 0o700
    # A directory others may write could hold planted cache files (numba unpickles them): not used.
    d.parent.chmod(0o777)
    other = _jit.cache_dir()
    assert not other.is_relative_to(d.parent) and other.name.startswith("telesurgery-console-numba-")
    assert other.stat().st_mode & 0o777 == 0o700  # a fresh directory of mkdtemp's
    other.rmdir()


def test_cache_directories_of_other_sources_are_pruned_after_a_month(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    root = tmp_path / "telesurgery-console" / "numba"
    stale, recent = root / "stale", root / "recent"
    for path in (stale, recent):
        path.mkdir(parents=True)
    month_ago = time.time() - _jit.STALE_S - 60
    os.utime(stale, (month_ago, month_ago))
    d = _jit.cache_dir()
    assert d.is_dir() and recent.is_dir() and not stale.exists()


def test_numba_imported_before_the_console_still_caches_in_the_consoles_directory(tmp_path):
    script = (
        "import numba; import console._jit as j; j.use_disk_cache(); print(numba.core.config.CACHE_DIR); "
        "print(j.cache_dir())"
    )
    used, expected = _python(script, drop=("NUMBA_CACHE_DIR",), XDG_CACHE_HOME=str(tmp_path)).split()
    assert used == expected and Path(used).is_relative_to(tmp_path)


def test_importing_the_kernels_touches_no_disk_until_the_first_compile(tmp_path):
    """A module of kernels imports without hashing sources, creating directories or setting the environment;
    the first compile sets the cache up, for the kernel it compiles and for the kernels that kernel calls."""
    script = (
        "import os, pathlib\n"
        "from console.safety import hybrid\n"
        "print(os.environ.get('NUMBA_CACHE_DIR'), pathlib.Path(os.environ['XDG_CACHE_HOME']).exists())\n"
        "hybrid.step_floats(hybrid.SafetyParams(), False, 0.1, 0.0, 1.0, 5e-5)\n"
        "print(os.environ['NUMBA_CACHE_DIR'])\n"
    )
    home = tmp_path / "home"
    before, after = _python(script, drop=("NUMBA_CACHE_DIR",), XDG_CACHE_HOME=str(home)).splitlines()
    assert before == "None False"
    assert pathlib.Path(after).is_relative_to(home)
    cached = {p.name.split("-")[0] for p in pathlib.Path(after).rglob("*.nbi")}
    assert {"hybrid._step_floats", "hybrid._range_floats", "hybrid._largest_force_float"} <= cached


_FIRST_TICKS = """
import json
import numba.core.registry
import numpy as np
from console.kinematics import _slave_inverse, _slave_parallel, _slave_stage
from console.safety import hybrid
from console.devices import master_kernel, measure_kernel, servo_kernel
from console.sim import orientation
from console.sim.world import World
from console.teleop import mapping

def signatures():
    return {
        f"{m.__name__}.{name}": [str(s) for s in obj.signatures]
        for m in (master_kernel, measure_kernel, servo_kernel, _slave_inverse, _slave_parallel, _slave_stage,
                  hybrid, orientation, mapping)
        for name, obj in vars(m).items()
        if isinstance(obj, numba.core.registry.CPUDispatcher)
    }

world = World()
before = signatures()
world.set_target(world.master.position_m + np.array([0.02, 0.01, -0.04]))  # moving, then pressing
for _ in range(600):
    world.step()
print(json.dumps({"before": before, "after": signatures(), "f_tissue_n": world.f_tissue.tolist()}))
"""


def test_a_world_compiles_its_kernels_when_built_not_in_its_ticks():
    """A kernel met for the first time (or with new argument types) in a tick would stall the 1 kHz loop
    for seconds: building the world compiles (or loads) every signature its ticks use. A fresh process,
    so that no earlier test has compiled them."""
    result = json.loads(_python(_FIRST_TICKS))
    assert len(result["before"]) >= 8
    entries = ("console.devices.master_kernel.step", "console.devices.measure_kernel.step",
               "console.kinematics._slave_inverse.inverse_floats", "console.sim.orientation._tool_rotation",
               "console.kinematics._slave_stage._newton_compiled",
               "console.kinematics._slave_parallel._inverse_compiled",
               "console.safety.hybrid._step_floats",
               "console.teleop.mapping._affine_rows")  # fmt: skip
    assert all(result["before"][name] for name in entries)  # the ticks' entry points, from the start
    assert result["after"] == result["before"]
    assert np.linalg.norm(result["f_tissue_n"]) > 0.0  # the run reached the tissue


def test_the_force_bounds_constants_have_one_type_whatever_the_parameters_hold():
    """A config from JSON may hold ints: the compiled law must still get its one signature (a new one
    would compile in the middle of a run) and the same numbers."""
    from console.safety import hybrid

    ints = hybrid.SafetyParams(
        m_kg=1, tau_max_n=20, k_min_n_per_m=100, k_max_n_per_m=10000, f_min_n=1, f_max_n=5
    )
    floats = hybrid.SafetyParams(
        m_kg=1.0, tau_max_n=20.0, k_min_n_per_m=100.0, k_max_n_per_m=1e4, f_min_n=1.0, f_max_n=5.0
    )
    c_int, c_float = hybrid._constants(ints, 1e-3), hybrid._constants(floats, 1e-3)
    assert c_int == c_float
    assert [type(x) for x in c_int] == [type(x) for x in c_float] == [float] * 10 + [bool, float, bool, bool]
    by_floats = hybrid.step_floats(floats, True, 0.01, 2.0, 3.0, 1e-3)
    signatures = list(hybrid._step_floats.signatures)
    assert hybrid.step_floats(ints, True, 0.01, 2.0, 3.0, 1e-3) == by_floats
    assert list(hybrid._step_floats.signatures) == signatures


def test_the_compiled_inverse_kinematics_gives_the_bits_of_its_python_source():
    """Random shaft directions, depths and rolls (20000): the compiled closed form and its Python source
    agree exactly. (With ``math.hypot`` in it they did not: the C library's rounds differently.)"""
    from console.kinematics import _slave_parallel as sp
    from console.kinematics.slave import default_slave_geometry

    constants = default_slave_geometry()._stage_constants
    rng = np.random.default_rng(7)
    n = rng.normal(size=(20000, 3)) * [0.3, 0.3, 1.0]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d, roll = rng.uniform(0.05, 0.2, 20000), rng.normal(size=(20000, 3))
    mismatches = 0
    for (nx, ny, nz), di, r in zip(n.tolist(), d.tolist(), roll.tolist(), strict=True):
        compiled = sp._inverse_compiled(nx, ny, nz, di, tuple(r), constants)
        mismatches += compiled != sp.inverse_floats(nx, ny, nz, di, tuple(r), constants)
    assert mismatches == 0


_INVERSE = """
import json
import numpy as np
from console.kinematics import slave
from console.kinematics.se3 import exp_so3
from console.kinematics.limits import WorkspaceError
rng = np.random.default_rng(9)
geometry = slave.default_slave_geometry()
out, previous = [], None
for k in range(3000):
    T = np.eye(4)
    T[:3, :3] = exp_so3(rng.normal(0.0, 0.8, 3))
    T[:3, 3] = [rng.normal(0.0, 0.04), rng.normal(0.0, 0.04), rng.uniform(0.0, 0.22)]
    try:
        j = slave.inverse_kinematics(T, geometry, rng.uniform(0.0, 0.008), previous)
        out.append([float(v).hex() for v in (*j.serial, *j.actuators, j.gripper_opening_m)])
        previous = j if k % 3 else None
    except WorkspaceError as e:
        out.append([e.limit, float(e.value).hex()])
print(json.dumps(out))
"""


def test_the_compiled_slave_inverse_kinematics_gives_the_bits_of_its_python_source():
    """3000 random tool poses, in and out of the workspace, with and without a previous solution: the
    compiled inverse kinematics (console.kinematics._slave_inverse) and its Python source give the same
    joints, or refuse with the same limit and value, to the last bit."""
    compiled = json.loads(_python(_INVERSE, NUMBA_DISABLE_JIT="0"))
    python = json.loads(_python(_INVERSE, NUMBA_DISABLE_JIT="1"))
    assert compiled == python
    refused = {r[0] for r in compiled if len(r) == 2}
    assert len(compiled) - len([r for r in compiled if len(r) == 2]) > 300  # enough solved poses
    assert {"cone_half_angle_rad", "insertion_m", "wrist_pitch_rad"} <= refused


_TOOL_ROTATION = """
import json
import numpy as np
from console.sim.orientation import tool_rotation
rng = np.random.default_rng(10)
out = []
for k in range(3000):
    p = rng.normal(0.0, 0.05, 3) + [0.0, 0.0, 0.1]
    if k % 10 == 0:
        p[:2] = rng.normal(0.0, 1e-13, 2)  # on the vertical: the shaft frame is the identity
    q = rng.normal(0.0, 1.0, 4) if k % 3 else [1.0, *rng.normal(0.0, 0.02, 3)]  # inside the dead-band too
    out.append([float(v).hex() for v in tool_rotation(p, q).ravel()])
print(json.dumps(out))
"""


def test_the_compiled_tool_rotation_gives_the_bits_of_its_python_source():
    """3000 random tips and shaft-relative orientations (tilts inside and outside the wrist dead-band, tips
    on the vertical): the compiled tool orientation and its Python source agree to the last bit."""
    compiled = json.loads(_python(_TOOL_ROTATION, NUMBA_DISABLE_JIT="0"))
    assert compiled == json.loads(_python(_TOOL_ROTATION, NUMBA_DISABLE_JIT="1"))


def test_the_compiled_stage_solve_gives_the_bits_of_its_python_source():
    """Random stage poses solved from seeds up to 10 mrad away (2000): the compiled Newton solve and its
    Python source agree exactly, converged or not."""
    from console.kinematics import _slave_parallel as sp
    from console.kinematics import _slave_stage as stage
    from console.kinematics.slave import default_slave_geometry

    geometry = default_slave_geometry()
    constants = geometry._stage_constants
    limits = (sp.PARALLEL_FK_TOL_M, sp.PARALLEL_FK_ACCEPT_M, sp.PARALLEL_FK_MAX_ITER)
    rng = np.random.default_rng(8)
    mismatches = 0
    for _ in range(2000):
        n = rng.normal(size=3) * [0.3, 0.3, 1.0]
        n /= np.linalg.norm(n)
        eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        pj = sp.parallel_inverse(tuple(n.tolist()), rng.uniform(0.05, 0.2), eye, geometry)
        seed = (np.array([pj[0], pj[1], pj[3], pj[4]]) + rng.normal(0, 0.01, 4)).tolist()
        args = (pj.t_p3_m, pj.l1_m, pj.l2_m, *seed, constants, *limits)
        mismatches += stage._newton_compiled(*args) != stage.newton(*args)
    assert mismatches == 0


def test_published_state_is_read_only_and_bad_input_changes_nothing():
    from console.devices.slave_arm import SlaveArm

    arm = MasterArm()
    for view in (arm.state.q_si, arm.state.qd_si, arm.T_base_handle, arm.J_b, arm.position_m, arm.rotation):
        with pytest.raises(ValueError, match="read-only"):
            view[0] = 1.0
    with pytest.raises(ValueError, match="finite"):
        MasterArm(q0=[math.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    slave = SlaveArm(DT, T)
    slave.step()
    for view in (*slave.screws, *slave.servo_state):
        with pytest.raises(ValueError, match="read-only"):
            view[0] = 1.0
    x, target = slave._servo_x.copy(), slave.target.copy()
    with pytest.raises(ValueError, match="six values"):
        slave.apply(np.zeros(2))
    slave.target = np.zeros(2)  # assigned past apply: refused by the step, before the kernel reads it
    with pytest.raises(ValueError, match="six values"):
        slave.step()
    np.testing.assert_array_equal(slave._servo_x, x)
    slave.apply(target)
    slave.step()


def test_read_only_or_transposed_inputs_compile_no_new_signature():
    """A target from a snapshot (read-only) or a transposed rotation (Fortran order) is copied into the
    kernels' one layout: no compile in the middle of a run."""
    from console.devices import servo_kernel
    from console.devices.slave_arm import SlaveArm

    arm = MasterArm()
    arm.step(arm.position_m + 0.01, arm.rotation.copy(), np.zeros(3), 0.0, DT)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    slave = SlaveArm(DT, T)
    slave.step()
    before = (list(mk.step.signatures), list(servo_kernel.step.signatures))
    p = arm.position_m.copy()
    p.flags.writeable = False
    R = np.asfortranarray(arm.rotation.T.T)
    arm.step(p, R.T.T, np.zeros(3), 0.0, DT)
    arm.step(arm.position_m, arm.rotation.T, np.zeros(3), 0.0, DT)  # views: not contiguous
    target = slave.target.copy()
    target.flags.writeable = False
    slave.apply(target)
    slave.step()
    assert (list(mk.step.signatures), list(servo_kernel.step.signatures)) == before


def test_arrays_made_by_the_kernels_take_the_float_paths():
    """A kernel loaded from the cache makes arrays whose float64 dtype (unpickled) equals numpy's but is not
    the same object: checks by identity sent half the ticks down the slow array code. Such arrays take the
    float paths."""
    from console.safety import multidof
    from console.teleop.controllers._base import float_axes
    from console.teleop.messages import MSG_LEN

    unpickled = pickle.loads(pickle.dumps(np.dtype(np.float64)))  # as numba's cache gives it
    made = np.zeros(3).view(unpickled)
    assert made.dtype == np.float64 and made.dtype is not np.dtype(np.float64)  # the case itself
    assert multidof._three(made) == [0.0, 0.0, 0.0]
    assert float_axes(np.zeros((3, MSG_LEN)), made)


def test_the_cache_says_whether_the_loops_kernels_are_compiled(tmp_path):
    assert not _jit.cache_is_warm(tmp_path)
    (tmp_path / "sim_abc").mkdir()
    (tmp_path / "sim_abc" / "measure_kernel.step-44.py311.nbi").touch()
    assert not _jit.cache_is_warm(tmp_path)  # another kernel's
    (tmp_path / "sim_abc" / "orientation._tool_rotation_floats-76.py311.nbi").touch()
    assert _jit.cache_is_warm(tmp_path)
    assert not _jit.cache_is_warm(tmp_path / "missing")


def test_a_cold_cache_is_filled_before_the_loop_process_starts_with_a_note(tmp_path):
    """A first run compiles the kernels in the starting process, saying so, so that the loop process (and
    its start timeout) meets a warm cache; a warm cache is left alone. A fresh process with an empty cache."""
    script = (
        "import io, sys\n"
        "from console import _jit\n"
        "from console.sim.client import warm_kernels\n"
        "print(_jit.cache_is_warm())\n"
        "note = io.StringIO()\n"
        "print(warm_kernels(note), repr(note.getvalue()))\n"
        "print(_jit.cache_is_warm(), warm_kernels(io.StringIO()))\n"
    )
    lines = _python(script, NUMBA_CACHE_DIR=str(tmp_path)).splitlines()
    assert lines[0] == "False"
    assert lines[1].startswith("True") and "compiling the 1 kHz loop's kernels" in lines[1]
    assert "kernels compiled in" in lines[1]
    assert lines[2] == "True False"
