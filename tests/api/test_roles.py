"""Who may call what: every operation of the app's own OpenAPI document against every kind of caller (no
token, observer, operator without and with the control lease, instructor), over the real World (whose
``handle`` checks the role and the lease), in this process. A refusal (401, 403, 409) changes nothing in the
loop. Then the lease itself: an e-stop from everyone, an instructor's take-over, a lease that times out, the
audit trail, and the lease in the state.

The expectations come from :data:`MATRIX`, written here from the roles' definitions (console.auth.roles,
console.sim.lease), not from the console's own route table, so a route given the wrong role fails here.
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from api_fake_world import FAKE_RUNNER, TOKEN, VIEWER_URL, InlineLoop
from fastapi.testclient import TestClient

from console.api import ExperimentManager, create_app
from console.api.maps import MapManager
from console.api.reconstructions import ReconstructionManager
from console.auth.signin import TOKEN_USER, Authenticator
from console.auth.users import Users
from console.sim import lease as lease_mod
from console.sim.world import World
from tests.ticking import ticking

USERS, OBSERVER_TOKEN = Users().add("olga", "observer", None)
USERS, OPERATOR_TOKEN = USERS.add("otto", "operator", None)
USERS, INSTRUCTOR_TOKEN = USERS.add("ines", "instructor", None)
TOKENS = {"observer": OBSERVER_TOKEN, "operator": OPERATOR_TOKEN, "instructor": INSTRUCTOR_TOKEN}
NAMES = {"observer": "olga", "operator": "otto", "instructor": "ines"}

#: The callers of the matrix; ``operator+lease`` has taken the control lease just before its request.
CALLERS = ("nobody", "observer", "operator", "operator+lease", "instructor")
_RANK = {"observer": 0, "operator": 1, "instructor": 2}

FAKE_ID = "0123456789ab"  # the shape of a job id (console.api.jobs.new_id), of no job
TARGET = {"position_m": [0.0, -0.05, 0.17]}  # the master's own target at start: in reach
MAP_GRID = {"controllers": ["pd"], "delay_ms": [0.0], "stiffness_n_per_m": [500.0], "duration_s": 1.0}
TUNE = {"instructor": {"operators_may_tune": True}}
SUPERVISORY = {"instructor": {"mode": "supervisory"}}
PLAN = {"waypoints": [{"position_m": [0.0, 0.0, 0.105], "speed_m_s": 0.01}]}


@dataclass(frozen=True)
class Case:
    """One request of an operation: ``role`` it needs (None: public), whether it moves something (the
    lease), and the status a caller who may gets (the route's own 404 for a fake id)."""

    role: str | None
    lease: bool = False
    ok: int = 200
    json: Any = None
    params: dict[str, Any] = field(default_factory=dict)
    path: str | None = None  # the template with its ids filled in
    setup: dict[str, dict] = field(default_factory=dict)  # role -> a config patch sent before
    ticks: bool = False  # the request waits for the world to move: the loop ticks on its own meanwhile


#: ``(METHOD, path template) -> {variant: Case}``: every operation of the OpenAPI document must be here.
MATRIX: dict[tuple[str, str], dict[str, Case]] = {
    ("GET", "/api/health"): {"": Case(None)},
    ("GET", "/api/whoami"): {"": Case("observer")},
    ("GET", "/api/lease"): {"": Case("observer")},
    ("POST", "/api/lease"): {"": Case("operator", json={})},
    ("DELETE", "/api/lease"): {"": Case("observer")},  # nobody's held in the matrix: nothing to release
    ("GET", "/api/events"): {"": Case("observer", params={"since": -1})},
    ("POST", "/api/session"): {"": Case(None, json={"token": TOKEN})},
    ("DELETE", "/api/session"): {"": Case("observer")},
    ("GET", "/api/state"): {"": Case("observer")},
    ("GET", "/api/config"): {"": Case("observer")},
    ("PATCH", "/api/config"): {
        "tuning": Case("instructor", json={"gains": {"kp_n_per_m": 1500.0}}),
        "tuning, operators may tune": Case(
            "operator", lease=True, json={"gains": {"kp_n_per_m": 1500.0}}, setup=TUNE
        ),
        "set-up": Case("instructor", json={"delay_ms": {"forward": 50}}),
        "set-up, operators may tune": Case("instructor", json={"delay_ms": {"forward": 50}}, setup=TUNE),
        "the tuning switch": Case("instructor", json={"operators_may_tune": True}),
        "the control mode": Case("operator", lease=True, json={"mode": "shared"}),
    },
    ("POST", "/api/plans"): {"": Case("operator", lease=True, json=PLAN, setup=SUPERVISORY)},
    ("GET", "/api/plans/{plan_id}"): {"": Case("observer", ok=404, path="/api/plans/7")},
    ("POST", "/api/plans/{plan_id}/abort"): {"": Case("operator", ok=404, path="/api/plans/7/abort")},
    ("GET", "/api/controllers"): {"": Case("observer")},
    ("POST", "/api/master/target"): {"": Case("operator", lease=True, json=TARGET)},
    ("POST", "/api/clutch"): {"": Case("operator", lease=True, json={"engaged": False})},
    ("POST", "/api/estop"): {"": Case("observer", json={"reason": "matrix"})},
    ("POST", "/api/reset"): {"": Case("operator", lease=True, json={"home": True})},
    ("POST", "/api/enable"): {"": Case("operator", lease=True)},
    ("POST", "/api/tissue/default"): {"": Case("instructor")},
    ("GET", "/api/tissue"): {"": Case("observer")},
    ("PATCH", "/api/tissue"): {"": Case("instructor", json={"scene": "single-inclusion"})},
    ("GET", "/api/tactile"): {"": Case("observer", ok=404)},  # no palpation scene in the matrix's world
    ("GET", "/api/tactile/map"): {"": Case("observer", ok=404)},
    ("GET", "/api/tactile/map.png"): {"": Case("observer", ok=404)},
    ("GET", "/api/camera"): {"": Case("observer")},
    ("PATCH", "/api/camera"): {
        "motion": Case("operator", lease=True, json={"joints": {"pan_rad": 0.05}}),
        "optics": Case("instructor", json={"fov_deg": 76.0}),
        "motion and optics": Case("instructor", json={"joints": {"pan_rad": 0.05}, "fov_deg": 76.0}),
    },
    ("GET", "/api/camera/frame.png"): {"": Case("observer", params={"width_px": 64, "height_px": 64})},
    ("POST", "/api/camera/reconstruct"): {
        "the arm steps": Case("operator", lease=True, ok=202, json={"size": [160, 128]}, ticks=True),
        "the arm stays": Case("operator", ok=202, json={"size": [160, 128], "move_arm": False}),
    },
    ("GET", "/api/experiments/tasks"): {"": Case("observer")},
    ("GET", "/api/experiments"): {"": Case("observer")},
    ("POST", "/api/experiments"): {"": Case("operator", ok=202, json={"task": "reach"})},
    ("GET", "/api/experiments/{experiment_id}"): {"": Case("observer", ok=404)},
    ("DELETE", "/api/experiments/{experiment_id}"): {"": Case("operator", ok=404)},
    ("POST", "/api/reconstructions"): {
        "": Case("operator", ok=202, json={"synthetic": {"seed": 0, "size": [160, 120]}})
    },
    ("GET", "/api/reconstructions"): {"": Case("observer")},
    ("GET", "/api/reconstructions/{rec_id}"): {"": Case("observer", ok=404)},
    ("GET", "/api/reconstructions/{rec_id}/mesh.ply"): {"": Case("observer", ok=404)},
    ("GET", "/api/reconstructions/{rec_id}/depth.npy"): {"": Case("observer", ok=404)},
    ("POST", "/api/reconstructions/{rec_id}/tissue"): {"": Case("instructor", ok=404)},
    ("POST", "/api/registrations"): {"": Case("operator", ok=422, json={})},  # who, not what comes out
    ("GET", "/api/registrations"): {"": Case("observer")},
    ("GET", "/api/registrations/{reg_id}"): {"": Case("observer", ok=404)},
    ("DELETE", "/api/registrations/{reg_id}"): {"": Case("operator", ok=404)},
    ("GET", "/api/recordings"): {"": Case("observer")},
    ("GET", "/api/recordings/{rec_id}"): {"": Case("observer", ok=404, path="/api/recordings/none.mcap")},
    ("DELETE", "/api/recordings/{rec_id}"): {
        "": Case("instructor", ok=404, path="/api/recordings/none.mcap")
    },
    ("GET", "/api/maps"): {"": Case("observer")},
    ("POST", "/api/maps"): {"": Case("operator", ok=202, json=MAP_GRID)},
    ("GET", "/api/maps/{map_id}"): {"": Case("observer", ok=404)},
    ("DELETE", "/api/maps/{map_id}"): {"": Case("operator", ok=404)},
    ("GET", "/api/maps/{map_id}/plot.png"): {"": Case("observer", ok=404)},
    ("GET", "/api/maps/{map_id}/data"): {"": Case("observer", ok=404)},
}


def expected(case: Case, caller: str) -> int:
    if case.role is None:
        return case.ok
    if caller == "nobody":
        return 401
    role = caller.split("+")[0]
    if _RANK[role] < _RANK[case.role]:
        return 403
    if case.lease and caller == "operator":
        return 409  # an operator moves only under the lease; an instructor may while nobody holds it
    return case.ok


class QueuedOnly(ReconstructionManager):
    """Takes jobs and never starts a worker: the matrix asks who may submit, not what comes out."""

    def _start_pending(self) -> None:
        return


def _operations() -> list[tuple[str, str]]:
    with tempfile.TemporaryDirectory() as tmp:
        maps = MapManager(tmp, workers=1, command=[sys.executable, "-c", "pass"])
        experiments, reconstructions = ExperimentManager(FAKE_RUNNER), QueuedOnly()
        app = create_app(
            InlineLoop(World()), token=TOKEN, viewer_url=VIEWER_URL, maps=maps,
            experiments=experiments, reconstructions=reconstructions,
        )  # fmt: skip
        ops = [(m.upper(), p) for p, item in app.openapi()["paths"].items() for m in item]
        for manager in (maps, experiments, reconstructions):
            manager.close()
    return ops


OPERATIONS = [
    (method, template, variant)
    for method, template in _operations()
    for variant in MATRIX.get((method, template), {"no case in MATRIX": None})
]


def held(w: World) -> dict:
    """What a refused request must leave as it was."""
    return {
        "config": w.config.to_json(),
        "master target": (np.asarray(w.target_p).tolist(), np.asarray(w.target_R).tolist(), w.gripper_cmd),
        "camera target": list(w.camera.target),
        "lease": None if w.lease is None else w.lease.to_json(),
        "tissue revision": w.tissue_revision,
        "mode": w.mode,
    }


def bearer(role: str) -> dict:
    return {"Authorization": f"Bearer {TOKENS[role]}"}


@pytest.fixture
def world():
    return World()


@pytest.fixture
def console(world, experiments, maps, tmp_path):
    """A client (no token of its own) of an app over the real World, and the World."""
    recordings = tmp_path / "recordings"
    recordings.mkdir()
    reconstructions = QueuedOnly()
    loop = InlineLoop(world)
    app = create_app(
        loop, token=TOKEN, viewer_url=VIEWER_URL, experiments=experiments, maps=maps,
        reconstructions=reconstructions, recordings_dir=recordings, auth=Authenticator(TOKEN, USERS),
    )  # fmt: skip
    with TestClient(app) as c:
        c.loop = loop  # type: ignore[attr-defined]
        yield c
    reconstructions.close()


@pytest.mark.parametrize(
    ("method", "template", "variant"), OPERATIONS, ids=[f"{m} {t} {v}".strip() for m, t, v in OPERATIONS]
)
@pytest.mark.parametrize("caller", CALLERS)
def test_every_operation_answers_each_role_as_the_matrix_says(console, world, method, template, variant,
                                                              caller):  # fmt: skip
    case = MATRIX.get((method, template), {}).get(variant)
    assert case is not None, f"{method} {template} is not in MATRIX: say who may call it"
    for role, patch in case.setup.items():
        r = console.patch("/api/config", json=patch, headers=bearer(role))
        assert r.status_code == 200, r.text
    if caller == "operator+lease":
        r = console.post("/api/lease", headers=bearer("operator"))
        assert r.status_code == 200, r.text
    headers = {} if caller == "nobody" else bearer(caller.split("+")[0])
    path = case.path or template.replace("{experiment_id}", FAKE_ID).replace("{rec_id}", FAKE_ID)
    path = path.replace("{map_id}", FAKE_ID)
    before = held(world)

    with ticking(console.loop) if case.ticks else contextlib.nullcontext():
        r = console.request(method, path, headers=headers, json=case.json, params=case.params)

    want = expected(case, caller)
    assert r.status_code == want, r.text
    if want == 401:
        assert r.headers["www-authenticate"] == "Bearer"
    if want == 403:
        # The edge answers before the body is read, with the route's least role (PATCH /api/config is the
        # operator's there); the loop names the role this very patch needs. Either outranks the caller.
        needed = r.json()["role_needed"]
        assert _RANK[caller.split("+")[0]] < _RANK[needed] <= _RANK[case.role], r.text
    if want == 409:
        assert r.json()["holder"] is None, r.text  # nobody holds it: take it first
    if want in (401, 403, 409):
        assert held(world) == before


def test_the_matrix_has_no_case_the_app_lacks():
    assert set(MATRIX) <= set(_operations())


# -- the lease -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("role", ["observer", "operator", "instructor"])
def test_an_estop_is_accepted_from_every_role_even_while_another_holds_the_lease(console, world, role):
    assert console.post("/api/lease", headers=bearer("operator")).status_code == 200
    r = console.post("/api/estop", json={"reason": f"{role} saw it"}, headers=bearer(role))
    assert r.status_code == 200, r.text
    assert r.json()["mode"] == "estop" and world.mode == "estop"


def test_an_instructor_takes_the_lease_over_and_the_operator_is_told_who_has_it(console, world):
    op, ins = bearer("operator"), bearer("instructor")
    assert console.post("/api/lease", headers=op).status_code == 200
    assert console.post("/api/master/target", json=TARGET, headers=op).status_code == 200

    r = console.post("/api/lease", json={}, headers=ins)
    assert r.status_code == 409, r.text  # not without take_over
    assert r.json()["holder"]["user"] == "otto"
    r = console.post("/api/lease", json={"take_over": True}, headers=op)
    assert r.status_code == 403 and r.json()["role_needed"] == "instructor"

    r = console.post("/api/lease", json={"take_over": True}, headers=ins)
    assert r.status_code == 200, r.text
    assert r.json()["holder"]["user"] == "ines"
    assert world.holding  # the robot holds until its new driver enables it
    before = held(world)
    r = console.post("/api/master/target", json=TARGET, headers=op)
    assert r.status_code == 409, r.text
    assert r.json()["holder"]["user"] == "ines" and r.json()["holder"]["role"] == "instructor"
    assert held(world) == before


def test_an_instructor_gives_the_lease_to_an_operator(console, world):
    op, ins = bearer("operator"), bearer("instructor")
    r = console.post("/api/lease", json={"to": "otto"}, headers=op)
    assert r.status_code == 403 and r.json()["role_needed"] == "instructor"  # granting is the instructor's
    assert world.lease is None
    for bad, field_name in (
        ({"to": "nobody"}, "to"),
        ({"to": "olga"}, None),
        ({"to": "otto", "via": "cli"}, "via"),
    ):
        r = console.post("/api/lease", json=bad, headers=ins)
        assert r.status_code in (409, 422), (bad, r.text)  # an unknown user, an observer, a bad channel
        if field_name is not None:
            assert r.json()["detail"][0]["loc"] == ["body", field_name], r.text
        assert world.lease is None
    assert console.post("/api/lease", json={"take_over": True}, headers=ins).status_code == 200
    r = console.post("/api/lease", json={"to": "otto"}, headers=ins)
    assert r.status_code == 200, r.text
    assert r.json()["holder"]["user"] == "otto" and r.json()["holder"]["via"] == "rest"
    assert world.holding  # taken from its holder: the robot holds until otto enables it
    assert console.post("/api/enable", headers=op).status_code == 200
    assert console.post("/api/master/target", json=TARGET, headers=op).status_code == 200
    assert console.post("/api/master/target", json=TARGET, headers=ins).status_code == 409
    events = console.get("/api/events", headers=ins).json()["events"]
    (given,) = [e for e in events if e["kind"] == "lease" and "gave the control lease" in e["message"]]
    assert given["values"]["user"] == "ines" and given["values"]["previous"]["user"] == "ines"
    r = console.post("/api/lease", json={"to": "otto", "via": "browser #7"}, headers=ins)
    assert r.status_code == 200 and r.json()["holder"]["via"] == "browser #7"


def test_an_observer_cannot_release_the_operators_lease(console, world):
    assert console.post("/api/lease", headers=bearer("operator")).status_code == 200
    r = console.delete("/api/lease", headers=bearer("observer"))
    assert r.status_code == 409 and r.json()["holder"]["user"] == "otto"
    assert world.lease is not None and world.lease.holder.user == "otto"
    assert console.delete("/api/lease", headers=bearer("instructor")).status_code == 200
    assert world.lease is None


def test_a_lease_not_renewed_ends_and_the_robot_holds(console, world, monkeypatch):
    now = [1000.0]
    monkeypatch.setattr(lease_mod.time, "monotonic", lambda: now[0])
    op = bearer("operator")
    assert console.post("/api/lease", headers=op).status_code == 200
    now[0] += 0.5 * lease_mod.LEASE_TIMEOUT_S
    assert console.post("/api/lease", headers=op).status_code == 200  # renewed
    now[0] += 0.9 * lease_mod.LEASE_TIMEOUT_S
    assert console.post("/api/clutch", json={"engaged": True}, headers=op).status_code == 200
    assert not world.holding

    now[0] += lease_mod.LEASE_TIMEOUT_S + 0.1
    r = console.post("/api/master/target", json=TARGET, headers=op)
    assert r.status_code == 409 and r.json()["holder"] is None, r.text
    assert world.lease is None and world.holding
    console.app.state.loop.run(10)  # a snapshot published since (the loop's do at 100 Hz)
    assert console.get("/api/lease", headers=op).json() == {"held": False, "holder": None}
    events = console.get("/api/events", headers=op).json()["events"]
    assert any(e["kind"] == "lease" and "not renewed" in e["message"] for e in events), events


def test_the_audit_trail_names_who_did_what(console):
    op, ins = bearer("operator"), bearer("instructor")
    assert console.post("/api/lease", headers=op).status_code == 200
    assert console.post("/api/master/target", json=TARGET, headers=op).status_code == 200
    assert console.patch("/api/config", json={"delay_ms": {"forward": 20}}, headers=ins).status_code == 200
    seen = console.get("/api/events", params={"since": -1}, headers=bearer("observer")).json()["events"]
    audit = [(e["values"]["user"], e["values"]["role"], e["message"]) for e in seen if e["kind"] == "audit"]
    assert ("otto", "operator") in {(u, r) for u, r, _ in audit}, audit
    assert any(u == "ines" and r == "instructor" and "PatchConfig delay_ms" in m for u, r, m in audit), audit
    lease = [e for e in seen if e["kind"] == "lease"]
    assert lease and lease[0]["values"]["user"] == "otto" and lease[0]["values"]["role"] == "operator"

    last = seen[-1]["seq"]
    assert console.get("/api/events", params={"since": last}, headers=op).json()["events"] == []
    assert console.post("/api/estop", headers=bearer("observer")).status_code == 200
    new = console.get("/api/events", params={"since": last}, headers=op).json()["events"]
    assert [e["values"].get("user") for e in new if e["kind"] == "audit"] == ["olga"]
    assert all(e["seq"] > last for e in new)


def test_the_state_carries_the_lease(console):
    r = console.get("/api/state", headers=bearer("observer"))
    assert r.status_code == 200 and r.json()["lease"] is None
    assert console.post("/api/lease", headers=bearer("operator")).status_code == 200
    lease = console.get("/api/state", headers=bearer("observer")).json()["lease"]
    assert (lease["user"], lease["role"], lease["via"]) == ("otto", "operator", "rest")
    assert lease["since_unix_s"] > 0


def test_the_console_token_is_an_instructor_that_moves_while_nobody_holds_the_lease(console):
    token = {"Authorization": f"Bearer {TOKEN}"}
    assert console.get("/api/whoami", headers=token).json()["role"] == "instructor"
    assert console.get("/api/whoami", headers=token).json()["user"] == TOKEN_USER
    assert console.post("/api/master/target", json=TARGET, headers=token).status_code == 200
    assert console.post("/api/lease", headers=bearer("operator")).status_code == 200
    assert console.post("/api/master/target", json=TARGET, headers=token).status_code == 409
