"""The 1 kHz loop's fast paths give the general path's results, bit for bit.

An unbatched record ``(n_axes,)`` with float gains takes the shortcuts (laws stepped in floats, the packed
message from a template, the channel's cached views); the same record as a batch of one, ``(1, n_axes)``,
or with array gains, takes the general array path. Both must agree exactly, sample after sample.
"""

import numpy as np
import pytest

from console.teleop import channel as chan
from console.teleop import switching
from console.teleop.controllers import CONTROLLERS, get_controller, validate_gains
from console.teleop.messages import MSG_LEN, Local, pack
from console.teleop.messages import TAG as TAG_SLOT

N_AXES = 3
N_STEPS = 40
NAMES = [*CONTROLLERS, *(f"{n}+tdpa" for n in CONTROLLERS)]


def same(a, b) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def same_tree(a, b) -> None:
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b)
        for p, q in zip(a, b, strict=True):
            same_tree(p, q)
    else:
        same(a, b)


def batched(tree):
    """Every array of a state, message or record as a batch of one."""
    if isinstance(tree, tuple):
        return type(tree)(*map(batched, tree)) if hasattr(tree, "_fields") else tuple(map(batched, tree))
    return np.asarray(tree)[None]


def wide(tree, n: int = 30):
    """A batch of ``n`` copies: past the size for which a runtime keeps its zero offset as a shared view."""
    if isinstance(tree, tuple):
        return (
            type(tree)(*(wide(t, n) for t in tree))
            if hasattr(tree, "_fields")
            else tuple(wide(t, n) for t in tree)
        )
    return np.broadcast_to(np.asarray(tree), (n, *np.shape(tree))).copy()


def unbatched(tree):
    if isinstance(tree, tuple):
        return type(tree)(*map(unbatched, tree)) if hasattr(tree, "_fields") else tuple(map(unbatched, tree))
    return np.asarray(tree)[0]


def random_local(rng, contact: bool) -> Local:
    f = rng.normal(0.0, 2.0, N_AXES) if contact else -np.zeros(N_AXES)  # -0.0 survives as it did
    return Local(rng.normal(0, 0.01, N_AXES), rng.normal(0, 0.05, N_AXES), rng.normal(0, 0.5, N_AXES), f)


def random_msg(rng) -> np.ndarray:
    msg = rng.normal(0.0, 0.05, (N_AXES, MSG_LEN))
    msg[:, TAG_SLOT] = -1.0
    return msg


def gains_of(name: str, kind: str, rng) -> dict:
    g = dict(validate_gains(name))
    if kind == "array":  # one value per axis, around the defaults
        g = {k: v * rng.uniform(0.5, 1.5, N_AXES) for k, v in g.items()}
    return g


@pytest.mark.parametrize("kind", ["float", "array"])
@pytest.mark.parametrize("name", NAMES)
def test_each_law_unbatched_equals_a_batch_of_one(name, kind):
    rng = np.random.default_rng(abs(hash((name, kind))) % 2**32)
    ctrl = get_controller(name)
    g = gains_of(ctrl.name, kind, rng)
    gb = {k: v[None] if isinstance(v, np.ndarray) else v for k, v in g.items()}
    dt = 1e-3
    for side in ("master", "slave"):
        init = ctrl.master_init if side == "master" else ctrl.slave_init
        step = ctrl.master_step if side == "master" else ctrl.slave_step
        local, msg = random_local(rng, True), random_msg(rng)
        st = init(g, local, msg, rng.normal(0, 1, N_AXES))
        st_b = batched(st)
        for k in range(N_STEPS):
            local, msg = random_local(rng, contact=k % 3 != 0), random_msg(rng)
            f, out, st = step(g, st, local, msg, dt)
            f_b, out_b, st_b = step(gb, st_b, batched(local), msg[None], dt)
            same(f, f_b[0])
            same(out, out_b[0])
            same_tree(st, unbatched(st_b))
            assert out.flags.writeable


@pytest.mark.parametrize("kind", ["float", "array"])
@pytest.mark.parametrize("name", ["kff_rsc", "rsc", "kff", "pd", "wave", "kff_rsc+tdpa"])
def test_switching_unbatched_equals_a_batch_of_one(name, kind):
    rng = np.random.default_rng(7)
    ctrl, other = get_controller(name), get_controller("kff")
    g = gains_of(ctrl.name, kind, rng)
    gb = {k: v[None] if isinstance(v, np.ndarray) else v for k, v in g.items()}
    g_other = dict(validate_gains("kff"))
    local, msg = random_local(rng, True), random_msg(rng)
    rts = [switching.start(ctrl, g, local, msg, s) for s in ("master", "slave")]
    rts_b = [switching.start(ctrl, gb, batched(local), msg[None], s) for s in ("master", "slave")]
    gw = {k: wide(v) if isinstance(v, np.ndarray) else v for k, v in g.items()}
    rts_w = [switching.start(ctrl, gw, wide(local), wide(msg), s) for s in ("master", "slave")]
    for k in range(N_STEPS):
        local, msg = random_local(rng, contact=k % 4 != 0), random_msg(rng)
        if k in (10, 25):  # to another law and back to this one: the fading offset on both paths
            c, gk, gkb = (other, g_other, g_other) if k == 10 else (ctrl, g, gb)
            sides = ("master", "slave")
            rts = [switching.switch(rt, c, gk, local, msg, s) for rt, s in zip(rts, sides, strict=True)]
            rts_b = [
                switching.switch(rt, c, gkb, batched(local), msg[None], s)
                for rt, s in zip(rts_b, sides, strict=True)
            ]
            gkw = {k: wide(v) if isinstance(v, np.ndarray) else v for k, v in gk.items()}
            rts_w = [
                switching.switch(rt, c, gkw, wide(local), wide(msg), s)
                for rt, s in zip(rts_w, sides, strict=True)
            ]
        for i, fn in enumerate((switching.master_step, switching.slave_step)):
            f, out, rts[i] = fn(rts[i], local, msg, 1e-3)
            f_b, out_b, rts_b[i] = fn(rts_b[i], batched(local), msg[None], 1e-3)
            same(f, f_b[0])
            same(out, out_b[0])
            same(rts[i].offset, rts_b[i].offset[0])
            same(rts[i].last_force, rts_b[i].last_force[0])
            f_w, out_w, rts_w[i] = fn(rts_w[i], wide(local), wide(msg), 1e-3)
            same(f, f_w[-1])
            same(out, out_w[-1])
            same(rts[i].offset, rts_w[i].offset[-1])


def pack_by_slot(local, f_act, tag, wave=0.0, wave_e=0.0, port_e=0.0) -> np.ndarray:
    """The message filled one slot at a time, the layout's definition."""
    shape = local.x.shape
    msg = np.empty((*shape, MSG_LEN))
    for i, s in enumerate((*local, f_act, wave, wave_e, port_e, tag)):
        msg[..., i] = 0.0 if isinstance(s, float) and s == 0.0 else s
    return msg


@pytest.mark.parametrize("shape", [(3,), (1,), (5, 1), (2, 4, 3)])
def test_pack_equals_the_slot_by_slot_fill(shape):
    rng = np.random.default_rng(3)
    local = Local(*(rng.normal(size=shape) for _ in range(4)))
    f = rng.normal(size=shape)
    cases = [
        {},
        {"wave": rng.normal(size=shape), "wave_e": 0.5, "port_e": rng.normal(size=shape[-1:])},
        {"port_e": -0.0, "wave": np.float64(0.0)},
    ]
    for kw in cases:
        for tag in (4.0, -1.0, np.array(2.0)):
            msg = pack(local, f, tag, **kw)
            same(msg, pack_by_slot(local, f, float(tag), **kw))
            assert msg.flags.writeable and msg.dtype == np.float64
    same(pack(local, 1.5, 3.0), pack_by_slot(local, 1.5, 3.0))  # a float force broadcasts


def test_pack_still_refuses_measurements_of_different_shapes():
    z = np.zeros(3)
    with pytest.raises(ValueError):
        pack(Local(z, z, np.zeros(1), z), z, 1.0)


CHANNEL_CASES = {
    "delay 0": dict(delay=0),
    "fixed delay": dict(delay=5),
    "delay changes": dict(delay=4, changes={15: 9, 40: 0, 60: 3}),
    "jitter": dict(delay=3, jitter=2),
    "loss": dict(delay=2, loss=0.2),
    "jitter, loss and changes": dict(delay=3, jitter=3, loss=0.1, changes={30: 8, 55: 1}),
}


def channel_run(case: dict, batch: tuple, in_place: bool, n: int = 90) -> list[np.ndarray]:
    """What the receiver sees, for a sender that refills one array in place or sends a new one each time."""
    rng = np.random.default_rng(11)
    init = rng.normal(size=(*batch, 4, MSG_LEN))
    kw = dict(capacity_samples=10, jitter_max_samples=case.get("jitter", 0), loss_prob=case.get("loss", 0.0))
    ch = chan.make_channel(init, case["delay"], rng=np.random.default_rng(5), **kw)
    packet = np.zeros_like(init)
    seen = []
    for k in range(n):
        if k in case.get("changes", {}):
            chan.set_delay(ch, case["changes"][k])
        values = rng.normal(size=packet.shape)
        if in_place:
            packet[...] = values
            rx = chan.step(ch, packet)
        else:
            rx = chan.step(ch, values)
        seen.append(rx.copy())
    return seen


@pytest.mark.parametrize("batch", [(), (2,)])
@pytest.mark.parametrize("case", list(CHANNEL_CASES))
def test_channel_reused_packet_equals_new_packets(case, batch):
    c = CHANNEL_CASES[case]
    for a, b in zip(channel_run(c, batch, True), channel_run(c, batch, False), strict=True):
        same(a, b)


@pytest.mark.parametrize("case", ["delay 0", "fixed delay", "delay changes"])
def test_channel_integer_mode_equals_array_mode(case):
    """One item alone (integer mode) and the same item in a batch whose other item has its own delay."""
    c = CHANNEL_CASES[case]
    rng = np.random.default_rng(2)
    n = 90
    sent = rng.normal(size=(n, 2, 4, MSG_LEN))
    init = rng.normal(size=(2, 4, MSG_LEN))
    alone = chan.make_channel(init[0], c["delay"], capacity_samples=10)
    pair = chan.make_channel(init, [c["delay"], 7], capacity_samples=10)
    packet = np.zeros((4, MSG_LEN))
    for k in range(n):
        if k in c.get("changes", {}):
            chan.set_delay(alone, c["changes"][k])
            chan.set_delay(pair, [c["changes"][k], 7])
        packet[...] = sent[k, 0]
        rx = chan.step(alone, packet)
        assert alone.scalar and not pair.scalar
        same(rx, chan.step(pair, sent[k])[0])
