"""The least-restrictive force-bounding law of report 6.1-6.2, made safe for sampled implementation.

Continuous law (6.23): inside the safe set any actuator force is allowed; on the upper boundary apply
``-tau_m``, on the lower one ``+tau_m`` (the saddle controls, see :mod:`console.safety.boundary`). Before
contact only the ``F_max`` part is active (the approach phase); once ``F >= F_min`` has been measured the
``F_min`` part is switched on too and stays on (``release=True`` hands the tool back to free motion). Outside
the set the law plays the saddle control of the violated side; the upper side wins a conflict, because
excess force injures while lost contact does not.

Sampled implementation. Evaluating that law once per sample and holding the result (zero-order hold) is not
safe: at 1 kHz a tool touching 1e4 N/m tissue at 1 m/s gains 10 N per sample, the boundary is crossed
between samples and braking starts late: the approach case touches down at 52.0 N, reaches 53.8 N in the
chattering against ``F_max`` that follows, and loses contact on the rebound when the command is dropped
(:func:`switching_law`, tests/safety). This module uses both remedies:

1. *Tightening by the worst case over one sample* (``sampled=True``). A command is admitted for the next
   sample only if every state it can reach during the sample, for every stiffness up to ``k_max`` and any
   instant of first contact, stays in the safe set. The set is a sublevel set of
   ``W_up = k_max m max(v, 0)^2 + (tau_m + F)^2 <= (tau_m + F_max)^2`` (6.13), and along any motion with
   ``tau`` held and ``k <= k_max``, ``dW_up/dt <= 2 k_max (tau + tau_m) max(v, 0)``. Over a sample ``h``,
   ``max(v, 0)`` stays below ``v_in = max(0, v + h max(0, tau - F_lo) / m)`` where ``F_lo = F - k_max h V``
   bounds the force from below and ``V = (|v| + h (tau_m + F) / m) / (1 - k_max h^2 / m)`` the speed. So
   ``tau`` is admissible if ``2 k_max h (tau + tau_m) v_in`` fits in the budget ``(tau_m + F_max)^2 - W_up``:
   linear, then quadratic in ``tau``, so the largest admissible force ``tau_hi`` is in closed form. The
   lower bound (6.21) is the mirror image (``tau_lo``, with an extra term for forces above ``tau_m``). The
   applied force is the command clipped to ``[tau_lo, tau_hi]``. As the budget runs out ``tau_hi`` falls
   continuously to ``-tau_m``, the saddle control, which keeps the continuous safe set invariant on its
   own. By induction the state never leaves the safe set: the bounds hold for the sampled plant exactly
   (measured: 50.000 N peak, 0.500 N least, to rounding), and the force tends continuously to ``-+tau_m`` as
   the state nears the boundary even without smoothing (steeply: the slope is about ``m / h``).
2. *A higher local rate* (``substeps``). Tightening costs admissible speed: at ``h = 1 ms`` the admissible
   touch-down speed is 0.948 m/s instead of 1.0247. The layer is meant to run on the slave's own force and
   velocity sensing ``substeps`` times per teleoperation sample (20 kHz by default), holding the high-level
   command meanwhile; then the touch-down speed is 1.021 m/s and the bound is still exact. A caller that
   can only call the layer once per teleoperation sample (the 1-DOF simulator's hook) still gets exact
   bounds, at the 1-ms speed.

The guarantee holds from any state inside the set. The contact phase starts at the first sample that
measures ``F >= F_min`` (and ``F > 0``); when the force crossed ``F_min`` within the sample before while the
command pulled the tool away, that first state can already lie outside the lower set (leaving faster than
``+tau_m`` can stop): the law then plays the saddle control at once, the force may dip below ``F_min`` for
that sample (by 1.2 % in the case the property tests found), and from the next state inside the set
the bound holds again.

The law has one form: :func:`_step_floats`, a function of floats, compiled; :func:`step` calls it directly
for one tool tip and, for a batch, through a compiled loop over the elements (:func:`_step_batch`), so the
loop's tick, the sweeps and the tests run the same arithmetic.

Smoothing (``smoothing_m_s > 0``) blends the command toward the saddle control as the velocity comes within
that distance of a boundary, as in the report's simulation (less jerk, slightly earlier braking); the clip
above still has the last word.

Sign convention: ``v`` and forces are positive into the surface; ``f_contact_n`` is the magnitude of the
contact force (``>= 0``) and the plant is ``m v' = tau - F``.

References: Cavusoglu 1997, sections 6.1-6.2, eqs. (6.4)-(6.6), (6.13)-(6.14), (6.21)-(6.23).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from console._jit import kernel
from console.safety.boundary import lower_margin_n, lower_speed_m_s, upper_margin_n, upper_speed_m_s

#: Forces closer than this fraction of ``tau_m`` to the command count as "not intervened" (round-off).
_INTERVENTION_TOL = 1e-9


@dataclass(frozen=True)
class SafetyParams:
    """Parameters of the force-bounding layer; defaults are the report's example of section 6.2.3."""

    m_kg: float = 1.0
    tau_max_n: float = 80.0
    k_min_n_per_m: float = 1e3
    k_max_n_per_m: float = 1e4
    f_min_n: float = 0.5
    f_max_n: float = 50.0
    #: Width of the blending band below each boundary (0: the report's pure switching law).
    smoothing_m_s: float = 0.0
    #: Local samples of the layer per teleoperation sample (see the module docstring).
    substeps: int = 20
    #: Tighten the boundary by the worst case over one sample; False is the plain zero-order-hold law.
    sampled: bool = True
    #: Enforce the ``F_min`` part once in contact (False: bound the force from above only). ``f_min_n = 0``
    #: switches it off too (see :attr:`keeps_contact`).
    maintain_contact: bool = True
    enabled: bool = True

    def __post_init__(self):
        for name in ("m_kg", "tau_max_n", "k_min_n_per_m", "k_max_n_per_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.k_min_n_per_m > self.k_max_n_per_m:
            raise ValueError(
                f"k_min_n_per_m ({self.k_min_n_per_m}) exceeds k_max_n_per_m ({self.k_max_n_per_m})"
            )
        if not 0.0 <= self.f_min_n < self.f_max_n:
            raise ValueError(f"need 0 <= f_min_n < f_max_n, got [{self.f_min_n}, {self.f_max_n}]")
        # Holding F_max statically takes F_max of actuator force; beyond that the set degenerates.
        if self.f_max_n > self.tau_max_n:
            raise ValueError(f"f_max_n ({self.f_max_n}) exceeds the actuator's tau_max_n ({self.tau_max_n})")
        if self.smoothing_m_s < 0.0:
            raise ValueError(f"smoothing_m_s must be >= 0, got {self.smoothing_m_s}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {self.substeps}")

    @property
    def keeps_contact(self) -> bool | np.ndarray:
        """Whether the ``F_min`` part acts once in contact. ``f_min_n = 0`` asks for no least force, so it
        does not: taken literally, "keep at least 0 N" would still forbid breaking contact, and since a
        contact force of 0 N is also free space, the latch would close there and push the tool into the
        tissue at ``tau_m`` whenever it retracts."""
        return bool(self.maintain_contact) and np.asarray(self.f_min_n) > 0.0  # per item for array params

    def check_dt(self, dt_s: float) -> None:
        """The box bound needs ``k_max h^2 / m < 1`` (a sample well below the contact period)."""
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        if self.k_max_n_per_m * dt_s * dt_s / self.m_kg >= 0.25:
            raise ValueError(f"dt_s = {dt_s} s is too long for k_max / m = {self.k_max_n_per_m / self.m_kg}")


@dataclass(frozen=True)
class SafetyState:
    """Explicit state of the layer: whether the contact phase (``F_min`` part) is on, per batch element."""

    #: A numpy bool (not a 0-d array) when the scalar float path made it.
    in_contact: np.ndarray | np.bool_ = field(default_factory=lambda: np.zeros((), dtype=bool))

    @staticmethod
    def initial(shape: tuple[int, ...] = (), in_contact: bool = False) -> SafetyState:
        return SafetyState(np.full(shape, in_contact, dtype=bool))


def switching_law(p: SafetyParams, in_contact, f_n, v_m_s, tau_cmd_n) -> np.ndarray:
    """The continuous-time law (6.23) evaluated at one instant: the command, or a saddle control.

    Held over a sample this is the plain zero-order-hold implementation, which is not safe (see above).
    """
    tm = p.tau_max_n
    tau = np.clip(tau_cmd_n, -tm, tm)
    low = np.asarray(in_contact) & p.keeps_contact & (lower_margin_n(p, f_n, v_m_s) <= 0.0)
    tau = np.where(low, tm, tau)
    return np.where(upper_margin_n(p, f_n, v_m_s) >= 0.0, -tm, tau)


def admissible_force_range(p: SafetyParams, f_n, v_m_s, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(tau_lo, tau_hi)``: held for ``dt_s``, any force in this range keeps the state in the safe set.

    ``tau_hi = -tau_m`` means only the saddle control is admissible against the upper bound (it keeps the
    set invariant on its own), ``tau_lo = +tau_m`` likewise for the lower bound. See the module docstring;
    computed element by element by the law's one form (:func:`_range_floats`).
    """
    f = np.maximum(np.asarray(f_n, dtype=float), 0.0)
    v = np.asarray(v_m_s, dtype=float)
    shape = np.broadcast_shapes(f.shape, v.shape)
    rows = _constant_rows(p, dt_s, shape)
    lo, hi = np.empty(math.prod(shape)), np.empty(math.prod(shape))
    _range_batch(rows, _flat(f, shape), _flat(v, shape), lo, hi)
    return lo.reshape(shape), hi.reshape(shape)


def _smooth(p: SafetyParams, contact, f, v, tau):
    """Blend toward the saddle controls within ``smoothing_m_s`` of a boundary (report 6.2.3)."""
    band = p.smoothing_m_s
    tm = p.tau_max_n
    to_up = np.where(f <= p.f_max_n, upper_speed_m_s(p, f) - v, -1.0)
    s_up = np.clip(1.0 - to_up / band, 0.0, 1.0)
    to_lo = np.where(f >= p.f_min_n, v - lower_speed_m_s(p, f), -1.0)
    s_lo = np.where(contact, np.clip(1.0 - to_lo / band, 0.0, 1.0), 0.0)
    tau = tau + s_lo * (tm - tau)
    return tau + s_up * (-tm - tau)


def step(
    p: SafetyParams,
    state: SafetyState,
    v_m_s,
    f_contact_n,
    f_cmd_n,
    dt_s: float,
    *,
    release=False,
) -> tuple[np.ndarray, SafetyState, np.ndarray | np.bool_]:
    """One local sample of the layer: ``(force_n, new_state, intervened)``, all shaped like the batch.

    ``dt_s`` is how long the returned force will be held (the layer's own sample, not the teleoperation
    period when it runs with substeps). A non-finite command is treated as zero force; a non-finite
    measurement gives zero force (the supervisor stops the robot on it).
    """
    v, f, cmd = (np.asarray(a, dtype=float) for a in (v_m_s, f_contact_n, f_cmd_n))
    shape = np.broadcast_shapes(v.shape, f.shape, cmd.shape, np.shape(state.in_contact))
    tm = p.tau_max_n
    if not p.enabled:
        return _fit(cmd, shape).copy(), state, np.zeros(shape, dtype=bool)
    p.check_dt(dt_s)
    if shape == () and np.ndim(release) == 0 and _has_float_path(p):
        tau_f, contact_f, hit_f = step_floats(p, bool(state.in_contact), float(v), float(f), float(cmd), dt_s,
                                              bool(release))  # fmt: skip
        return np.asarray(tau_f), SafetyState(np.bool_(contact_f)), np.bool_(hit_f)
    measured = np.isfinite(v) & np.isfinite(f)
    finite_cmd = np.isfinite(cmd)
    if p.sampled and not p.smoothing_m_s > 0.0:
        return _step_arrays(p, state, v, f, cmd, dt_s, release, shape)
    v = np.where(measured, v, 0.0)
    f = np.where(measured, np.maximum(f, 0.0), 0.0)
    tau_cmd = np.minimum(np.maximum(np.where(finite_cmd, cmd, 0.0), -tm), tm)
    # Contact is a measured force of at least F_min, and above zero: 0 N is also free space.
    contact = (state.in_contact | ((f >= p.f_min_n) & (f > 0.0))) & ~np.asarray(release, dtype=bool)
    if p.sampled:
        # Smoothing blends the command toward the saddle controls first; the sampled law then has the last
        # word on the blended command, and the intervention is measured against the operator's.
        smoothed = _smooth(p, contact, f, v, tau_cmd)
        tau, new_state, _ = _step_arrays(p, state, v, f, np.where(finite_cmd, smoothed, np.nan), dt_s,
                                         release, shape)  # fmt: skip
        tau = np.where(measured, tau, 0.0)
    else:
        tau = np.where(measured, switching_law(p, contact, f, v, tau_cmd), 0.0)
        new_state = SafetyState(_fit(contact, shape))
    intervened = (np.abs(tau - tau_cmd) > _INTERVENTION_TOL * tm) | ~finite_cmd | ~measured
    return _fit(tau, shape), new_state, _fit(intervened, shape)


def _step_arrays(p, state, v, f, cmd, dt_s, release, shape):
    """The sampled law over a batch, element by element by its one form (:func:`_step_floats`)."""
    rows = _constant_rows(p, dt_s, shape)
    n = math.prod(shape)
    tau, contact, hit = np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    in_contact = _flat(np.asarray(state.in_contact, dtype=np.bool_), shape)
    rel = _flat(np.asarray(release, dtype=np.bool_), shape)
    _step_batch(rows, in_contact, _flat(v, shape), _flat(f, shape), _flat(cmd, shape), rel, tau, contact, hit)
    return tau.reshape(shape), SafetyState(contact.reshape(shape)), hit.reshape(shape)


def _flat(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` broadcast to ``shape``, as a contiguous 1-d array (the batch kernels' layout)."""
    return np.ascontiguousarray(np.broadcast_to(a, shape)).reshape(-1)


#: The law's constants per batch element for the last ``(params, dt_s, shape)`` seen (a sweep calls the layer
#: every sample with the same ones).
_last_rows: tuple = (None, None, None, None)


def _constant_rows(p: SafetyParams, dt_s: float, shape: tuple[int, ...]) -> np.ndarray:
    """The law's constants (:func:`_constants`, floats; the flags as 1.0 or 0.0) as rows, one column per batch
    element, or a single column when the parameters are scalars."""
    global _last_rows
    last = _last_rows
    if last[0] is p and last[1] == dt_s and last[2] == shape:
        return last[3]
    c = _constants(p, dt_s)
    if c[12] or all(np.ndim(x) == 0 for x in c[:12]):  # scalar parameters
        rows = np.array([[float(x)] for x in c[:12]])
    else:  # per-element parameters (a sweep over bounds or masses)
        rows = np.stack([_flat(np.asarray(x, dtype=float), shape) for x in c[:12]])
    _last_rows = (p, dt_s, shape, rows)
    return rows


def _fit(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return a if a.shape == shape else np.broadcast_to(a, shape).copy()


# The sampled law in floats: the one form of the law (see the module docstring). A single tool tip calls it
# as it is; batches through the compiled loops at the end of the module.


def _has_float_path(p: SafetyParams) -> bool:
    return p.sampled and not p.smoothing_m_s > 0.0


#: The constants of the law for the last ``(params, dt_s)`` seen: the loop passes the same ones every tick.
_last_constants: tuple = (None, None, None)


def _constants(p: SafetyParams, dt_s: float) -> tuple:
    """``(h, m, tm, k h, 2 k h, 1 - k h^2 / m, k m, (tm + F_max)^2, (tm - F_min)^2, F_min, keeps_contact,
    intervention tolerance, float path, dt valid)``: each computed by the operations (and in the order) of
    :func:`admissible_force_range`, so the same numbers."""
    global _last_constants
    last = _last_constants
    if last[0] is p and last[1] == dt_s:
        return last[2]
    h = float(dt_s)
    m, tm, k = p.m_kg, p.tau_max_n, p.k_max_n_per_m
    kh = k * h
    dt_valid = dt_s > 0.0 and not k * dt_s * dt_s / m >= 0.25  # SafetyParams.check_dt, without raising
    # Floats and bools whatever the parameters hold (an int from a JSON config): the compiled law takes one
    # signature, never a new one (a compile) in the middle of a run.
    values = (h, m, tm, kh, 2.0 * k * h, 1.0 - kh * h / m, k * m, (tm + p.f_max_n) ** 2,
              (tm - p.f_min_n) ** 2, p.f_min_n)  # fmt: skip
    c: tuple
    try:
        c = (*map(float, values), bool(p.keeps_contact), float(_INTERVENTION_TOL * tm),
             bool(p.enabled and _has_float_path(p)), bool(dt_valid))  # fmt: skip
    except (TypeError, ValueError):  # array-valued parameters (a sweep): the array law only
        c = (*values, p.keeps_contact, _INTERVENTION_TOL * tm, False, False)
    _last_constants = (p, dt_s, c)
    return c


def _largest_force_float(v: float, f_lo: float, budget: float, h: float, m: float, tm: float) -> float:
    """:func:`_largest_force` for floats (same expressions, same order)."""
    if not budget >= 0.0:
        return -tm
    s = f_lo - m * v / h + tm
    q = 4.0 * budget * m / h
    root = math.sqrt(s * s + q)
    if v > 0.0:
        linear = budget / v - tm
        if linear <= f_lo:
            return linear if linear <= tm or linear != linear else tm
    tau = (0.5 * (s + root) if s >= 0.0 else q / (2.0 * (root - s))) - tm
    return tau if tau <= tm or tau != tau else tm  # np.minimum: a NaN wins


def _range_floats(c: tuple, f: float, v: float) -> tuple[float, float]:
    """:func:`admissible_force_range` for one state with ``f >= 0``, from :func:`_constants`."""
    h, m, tm, kh, two_kh, denom, km, up_total, down_total = c[:9]
    speed_bound = (abs(v) + h * (tm + f) / m) / denom
    f_lo = max(f - kh * speed_bound, 0.0)  # a NaN stays (first argument), as np.maximum
    f_hi = f + kh * speed_bound
    v_in, v_out, up, down = max(v, 0.0), min(v, 0.0), tm + f, tm - f
    w_up = km * (v_in * v_in) + up * up
    tau_hi = _largest_force_float(v, f_lo, (up_total - w_up) / two_kh, h, m, tm)
    w_lo = km * (v_out * v_out) + down * down
    above = two_kh * speed_bound * max(f_hi - tm, 0.0)
    tau_lo = -_largest_force_float(-v, -f_hi, (down_total - w_lo - above) / two_kh, h, m, tm)
    return tau_lo, tau_hi


def admissible_force_range_floats(
    p: SafetyParams, f_n: float, v_m_s: float, dt_s: float
) -> tuple[float, float]:
    """:func:`admissible_force_range` for one state, in floats."""
    return _range_floats(_constants(p, dt_s), max(f_n, 0.0), v_m_s)


def step_floats(
    p: SafetyParams, in_contact: bool, v: float, f: float, cmd: float, dt_s: float, release: bool = False
) -> tuple[float, bool, bool]:
    """:func:`step` for one tool tip in floats: ``(force_n, in_contact, intervened)``.

    Only for enabled, sampled parameters without smoothing (``step`` checks and dispatches); ``dt_s`` must
    have passed :meth:`SafetyParams.check_dt`.
    """
    return _step_floats(_constants(p, dt_s), in_contact, v, f, cmd, release)


def _step_floats(c: tuple, in_contact: bool, v: float, f: float, cmd: float, release: bool):
    tm, f_min, maintain_contact, tol = c[2], c[9], c[10], c[11]
    measured = math.isfinite(v) and math.isfinite(f)
    if measured:
        f = max(f, 0.0)
    else:
        v = f = 0.0
    finite_cmd = math.isfinite(cmd)
    tau_cmd = min(max(cmd if finite_cmd else 0.0, -tm), tm)
    contact = (in_contact or (f >= f_min and f > 0.0)) and not release
    tau_lo, tau_hi = _range_floats(c, f, v)
    if not (contact and maintain_contact):
        tau_lo = -tm
    if measured:  # np.minimum(np.maximum(...)): a NaN on either side wins
        tau = tau_cmd if tau_cmd >= tau_lo or tau_cmd != tau_cmd else tau_lo
        tau = tau if tau <= tau_hi or tau != tau else tau_hi
    else:
        tau = 0.0
    intervened = abs(tau - tau_cmd) > tol or not finite_cmd or not measured
    return tau, contact, intervened


# The float law compiled as it is (console._jit): the loop's force bound runs it every tick. The names are
# rebound, so the compiled functions call each other and every caller gets them.
_largest_force_float = kernel(_largest_force_float)
_range_floats = kernel(_range_floats)
_step_floats = kernel(_step_floats)


@kernel
def _row_constants(rows, j):
    """Column ``j`` of :func:`_constant_rows` as the law's constants tuple (the float path's types)."""
    return (rows[0, j], rows[1, j], rows[2, j], rows[3, j], rows[4, j], rows[5, j], rows[6, j], rows[7, j],
            rows[8, j], rows[9, j], rows[10, j] != 0.0, rows[11, j], True, True)  # fmt: skip


@kernel
def _step_batch(rows, in_contact, v, f, cmd, release, tau, contact, hit):
    """:func:`_step_floats` for every element (outputs written in place)."""
    per_element = rows.shape[1] > 1
    for i in range(v.size):
        c = _row_constants(rows, i if per_element else 0)
        tau[i], contact[i], hit[i] = _step_floats(c, in_contact[i], v[i], f[i], cmd[i], release[i])


@kernel
def _range_batch(rows, f, v, lo, hi):
    """:func:`_range_floats` for every element (outputs written in place)."""
    per_element = rows.shape[1] > 1
    for i in range(v.size):
        lo[i], hi[i] = _range_floats(_row_constants(rows, i if per_element else 0), f[i], v[i])
