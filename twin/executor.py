"""The executor: the one imperative shell around the pure kernels. Every motion
of every module, interactive or in a 100,000-trial campaign, goes through
`Executor.move`, `move_until` or `spiral`: plan the profile, check the
interlocks, compute sensor events in closed form (twin.sensing), pace (interactive only),
commit the new state, emit events (batch of one only)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from functools import lru_cache

import numpy as np

from . import motion
from .compiled import fill_rows, put_rows
from .errors import EstopEngaged, Stopped
from .events import CellEvent, Check, Dwell, EstopStop, Interrupted, Motion, Pacer, Sink, Switch, mm, scalar
from .hits import Latched, beam_state_at, first, sniff_state_at
from .hits import latch as latch_hits
from .holeshape import hole_shape
from .interlocks import check_move
from .model import BEAMS, MODULES, CellModel
from .sensing import Sense, retime, sense, static_sniff
from .state import (
    TOOL_NAMES,
    TOOL_SNIFFER,
    CellState,
    level_sigmas,
    tools_on,
)
from .truth import CellTruth, true_xy

ENTER, LEAVE = 0, 1  # sniffer event kinds (same axis as break, make)


@dataclass
class Moved:
    """What one segment did: its profile, start time and the latched readings."""

    seg: motion.Segment
    t0: np.ndarray  # (B,) start time, s
    beams: dict[int, Latched]  # tool -> readings over the three beams (G = 3)
    sniff: Latched | None  # readings over the holes (G = H)


@lru_cache(maxsize=8)
def _NO_READING(b: int, g: int) -> Latched:
    """No switch over g sensors in b trials: one read-only set of zeros per shape,
    shared (a campaign asks at every motion; writing into it raises)."""
    z, r, v = np.zeros((b, g, 2)), np.zeros((b, g, 2, 2)), np.zeros((b, g, 2), dtype=bool)
    for a in (z, r, v):
        a.flags.writeable = False
    return Latched.fixed(z, v, z, z, r)


def take(truth: CellTruth, idx: np.ndarray) -> CellTruth:
    """The truth of a subset of the batch."""
    names = (f.name for f in fields(truth))  # not its cached values (they are the whole batch's)
    return replace(truth, **{k: v[idx] for k in names if isinstance(v := getattr(truth, k), np.ndarray)})


class Executor:
    def __init__(self, model: CellModel, truth: CellTruth, state: CellState, rng: np.random.Generator,
                 sink: Sink | None = None, pacer: Pacer | None = None, per_trial: bool = False,
                 should_stop: Callable[[], bool] | None = None):
        """`per_trial` (campaigns): a trial that an interlock or a failed step refuses
        stops where it is, with its reason in `state.refused`, and the others go
        on; otherwise (the interactive cell) the refusal is raised and nothing moves."""
        self.model, self.truth, self.st, self.rng = model, truth, state, rng
        self.per_trial = per_trial
        self.should_stop = should_stop  # asked at every committed motion (a campaign's cancel)
        self.sink, self.pacer = sink, pacer
        sc = model.scenario
        self.sc = sc
        self.lat = (sc.crossbeam.latency_min_us * 1e-6, sc.crossbeam.latency_max_us * 1e-6)
        self.spent: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(state.batch))
        self.sig_beam, self.sig_sniff = level_sigmas(model)
        self.inject = True  # injected faults on (off while a supervised calibration runs)
        self.paused = {m: np.zeros(state.batch, dtype=bool) for m in range(len(MODULES))}
        if sink is not None and state.batch != 1:
            raise ValueError("events are emitted for a batch of one only")

    # ---- refusals -------------------------------------------------------
    @property
    def live(self) -> np.ndarray:
        """(B,) bool: trials still running (not refused)."""
        return self.st.running.copy()

    def refuse(self, mask: np.ndarray, reason: str) -> None:
        """Stop the running trials in `mask` for `reason`: from now on they stand still."""
        self.st.refuse(mask, reason)

    def fail(self, mask: np.ndarray, reason: str, error: type[Exception], message: str) -> None:
        """A step that failed in the trials of `mask`: in a campaign they are refused
        and the rest go on; in the interactive cell the error is raised."""
        mask = mask & self.live
        if not mask.any():
            return
        if not self.per_trial:
            raise error(message)
        self.refuse(mask, reason)

    def _refuser(self):
        return self.refuse if self.per_trial else None

    def moving(self, module: int) -> np.ndarray:
        """(B,) bool: trials in which `module` obeys the commands (running, not paused)."""
        return self.live & ~self.paused[module]

    @contextmanager
    def only(self, module: int, mask: np.ndarray):
        """Within the block, `module` moves in the trials of `mask` only; in the others
        it stands still and its clock stands (a step that some trials repeat)."""
        before = self.paused[module]
        self.paused[module] = before | ~mask
        try:
            yield
        finally:
            self.paused[module] = before

    def _hold(self, r0: np.ndarray, r1: np.ndarray, module: int) -> np.ndarray:
        """Refused trials, and those where the module is paused, stand still."""
        moving = self.moving(module)
        return r1 if moving.all() else np.where(moving[:, None], r1, r0)  # (most moves: every trial moves)

    # ---- helpers -------------------------------------------------------
    def check_moves(self, module: int, steps: list[tuple[str, object]]) -> None:
        """Check a sequence of moves ("xy", target (B, 2)) / ("z", height) against
        the interlocks, each from where the one before ends, moving nothing."""
        st = self.st.copy()
        for kind, target in steps:
            r0 = st.r[:, module].copy()
            r1 = r0.copy()
            if kind == "xy":
                r1[:, :2] = target
                p1 = true_xy(self.truth, module, r1[:, :2])
            else:
                r1[:, 2] = target
                p1 = st.p_true[:, module]
            check_move(self.model, self.truth, st, module, r0, r1, p1)
            st.r[:, module], st.p_true[:, module] = r1, p1

    def emit(self, event: CellEvent) -> None:
        if self.sink is not None:
            self.sink(event)

    def now(self) -> np.ndarray:
        return self.st.clock.max(axis=1)

    def flag(self, name: str, mask: np.ndarray, what: str, action: str, value: float | None = None,
             module: int | None = None, alarm: bool = True) -> None:
        """A strategy check fired in the trials of `mask`: kept per trial in
        estimates['flags'] (or, not an alarm but a step the plan asked for, in
        estimates['actions']), and said on the stream (a `check` event at `module`'s
        clock, default the latest) when it fired in the trial shown."""
        kept = self.st.estimates.setdefault("flags" if alarm else "actions", {})
        kept[name] = kept.get(name, np.zeros(self.st.batch, dtype=bool)) | mask
        if mask[0]:
            t = self.now()[0] if module is None else self.st.clock[0, module]
            self.emit(Check(float(t), what, action, value))

    def sync(self) -> None:
        """Serial command: every module's clock jumps to the latest."""
        self.st.clock[:] = self.now()[:, None]

    def hole_shape(self):
        """The holes as the sniffer's spot sees them (round, or a prism's polygon turned with its plate)."""
        return hole_shape(self.model, self.truth)

    def in_range(self, z_module: np.ndarray) -> np.ndarray:
        return self.model.sniffer_in_range(z_module)

    def dwell(self, module: int, dt: float, cat: str, what: str) -> None:
        t0 = self.st.clock[:, module].copy()
        self.emit(Dwell(scalar(t0), MODULES[module], what, float(dt)))
        try:
            self._pace(t0 + dt)
        except Interrupted as stop:
            t = max(stop.t_s, float(t0[0]))
            self.st.clock[:, module] = t
            self.spent[cat] += t - t0
            self.stopped(module, t)
        dt = np.where(self.paused[module], 0.0, dt)
        self.st.clock[:, module] += dt
        self.spent[cat] += dt

    def stopped(self, module: int, t_s: float):
        """An e-stop landed at t_s with `module` where the state now has it: say so
        on the stream (the viewer and the recorder see where it stopped) and raise."""
        self.emit(EstopStop(float(t_s), MODULES[module], mm(self.st.r[:, module])))
        raise EstopEngaged(f"e-stop: {MODULES[module]} stopped at t = {t_s:.3f} s")

    def latch(self, seg, s: Callable[[], np.ndarray], valid) -> Latched:
        """The readings of switches s(g) (valid (B, G, 2)) latched over segment `seg`, an
        injected dropped reading left out (`hits.latch`)."""
        p = self.sc.faults.drop_reading_p if self.inject else 0.0
        if p > 0:  # an injected fault: the switch happens, the controller never hears of it
            kept = self.rng.random(valid.shape) >= p
            lost = valid & ~kept
            self.st.hidden["dropped"] = self.st.hidden.get("dropped", 0) + lost.reshape(valid.shape[0], -1).sum(axis=1)
            valid = valid & kept
            if self.sc.strategy.opt("fault_checks"):
                self._level_check(lost)
        return latch_hits(seg, s, valid, self.lat, self.rng)

    def _level_check(self, lost: np.ndarray) -> None:
        """The controller reads each sensor's level at the end of a motion and compares
        it with the edges it heard: one edge of a sensor lost in a motion leaves them
        disagreeing (both lost, they agree, and nothing shows). Fault checks raise the
        strategy's 'lost_reading' flag; the measurement that missed it knows anyway
        (a pass short of six switches, an edge search that found nothing)."""
        noticed = np.any(lost[..., 0] ^ lost[..., 1], axis=1) & self.live
        self.flag("lost_reading", noticed, "a sensor's level disagrees with the edges heard: a reading was lost",
                  "leave it out")

    def _pace(self, t_end: np.ndarray) -> None:
        if self.pacer is not None:
            self.pacer.until(scalar(t_end))

    # ---- committing ----------------------------------------------------
    def _finish(self, module: int, seg: motion.Segment, sensed: Sense, p1: np.ndarray, cat: str,
                s_cut: np.ndarray | None = None, settle: bool = True) -> Moved:
        if self.should_stop is not None and self.should_stop():
            raise Stopped("stopped on request")
        st = self.st
        t0 = st.clock[:, module].copy()
        full = s_cut is None
        s_cut = seg.length.copy() if full else s_cut
        if self.sink is not None:
            self.emit(Motion(scalar(t0), MODULES[module], from_mm=mm(seg.r0), to_mm=mm(motion.point_at_s(seg, s_cut)),
                             planned_to_mm=mm(seg.r1), duration_s=scalar(motion.t_at(seg, s_cut)),
                             v0_mm_s=scalar(seg.v0), v1_mm_s=scalar(seg.v1), vmax_mm_s=scalar(seg.vp),
                             accel_mm_s2=scalar(seg.a), category=cat))
        interrupted = None
        if self.pacer is not None:
            try:
                self.pacer.until(scalar(t0 + motion.t_at(seg, s_cut)))
            except Interrupted as stop:  # (it may land in the settle before this motion began)
                interrupted = Interrupted(max(stop.t_s, float(t0[0])))
                s_cut = motion.s_at(seg, np.array([interrupted.t_s]) - t0)
                s_cut = np.minimum(s_cut, seg.length)
        ran_out = full and interrupted is None  # s_cut is the segment's length: nothing was cut short
        stopped = float(np.max(seg.v1)) == 0.0 and (ran_out or bool(np.all(s_cut >= seg.length - 1e-12)))
        dur, st.r[:, module] = motion.end_at_s(seg, s_cut)
        cut = None if ran_out else s_cut < seg.length
        if cut is not None and np.any(cut):  # stopped short: the true position where it stopped
            p1 = np.where(cut[:, None], true_xy(self.truth, module, st.r[:, module, :2]), p1)
        st.p_true[:, module] = p1
        # a stop settles; a null segment (a trial that stands still: refused, or already there) does not
        settles = settle and (stopped or interrupted)
        extra = np.where(seg.length > 0, self.sc.motion.settle_s, 0.0) if settles else 0.0
        st.clock[:, module] = t0 + dur + extra
        self.spent[cat] += dur + extra
        # repeatability: only a settled xy stop draws a new eps; a z-only move leaves the xy
        # forcer, and its eps, where they were; in motion the forcer has none (jitter instead)
        moved_xy = ((seg.u[:, 0] != 0) | (seg.u[:, 1] != 0)) & (s_cut > 0)
        if stopped or interrupted:
            fresh = self.rng.standard_normal((st.batch, 2))
            fresh *= self.sc.modules.repeatability_um
            fresh *= 1e-3
            put_rows(st.eps[:, module], fresh, moved_xy)
        else:
            fill_rows(st.eps[:, module], 0.0, moved_xy)
        mine = tools_on(self.model, module)
        other = None  # (B, 3) the beams another module's tool holds broken, if any does
        for t in range(2):
            if t not in mine and st.blocked[:, t].any():
                other = st.blocked[:, t].copy() if other is None else other | st.blocked[:, t]
        # every switch of a whole segment happened: its switch points are not needed to say so
        cut_at = None if ran_out and sensed.whole else s_cut
        beams = {t: _NO_READING(st.batch, 3) for t in mine}  # tools far from the beams saw nothing
        for tool, (h, lat) in sensed.beams.items():
            v = beam_state_at(h, st.blocked[:, tool], st.beam_noise[:, tool], cut_at)
            seen = v & lat.valid  # (lost readings)
            if other is not None:  # another tool holds the beam broken: it does not switch for this one
                seen &= ~other[..., None]
            beams[tool] = lat.seen(seen, t0)
        sniff = None
        if sensed.sniff is not None:
            h, lat = sensed.sniff
            v, st.sniff, st.sniff_noise = sniff_state_at(h, st.sniff, st.sniff_noise, cut_at)
            sniff = lat.seen(v & lat.valid, t0)
        elif any(t == TOOL_SNIFFER for t in tools_on(self.model, module)):
            static_sniff(self, module)
        if self.sink is not None:
            self._emit_switches(module, beams, sniff)
        if interrupted is not None:
            self.stopped(module, interrupted.t_s)
        return Moved(seg, t0, beams, sniff)

    def _emit_switches(self, module, beams, sniff) -> None:
        evs = []
        for tool, lat in beams.items():
            for j in range(3):
                for k in range(2):
                    if lat.valid[0, j, k]:
                        evs.append((lat.t[0, j, k], {"sensor": "beam", "beam": BEAMS[j],
                                                     "state": ("broken", "made")[k], "tool": TOOL_NAMES[tool]},
                                    lat, j, k))
        if sniff is not None:
            for j in range(sniff.valid.shape[1]):
                for k in range(2):
                    if sniff.valid[0, j, k]:
                        evs.append((sniff.t[0, j, k], {"sensor": "sniffer", "state": ("hole", "surface")[k],
                                                       "hole": j, "tool": "sniffer"}, sniff, j, k))
        for t, info, lat, j, k in sorted(evs, key=lambda e: e[0]):
            self.emit(Switch(float(t), MODULES[module], **info, latched_t_s=float(lat.t_latch[0, j, k]),
                             latched_mm=mm(lat.r_latch[0, j, k])))

    # ---- the motions ---------------------------------------------------
    def move(self, module: int, xy=None, z=None, speed: float | None = None, v0=0.0, v1=0.0,
             cat: str = "transport", skip: frozenset[str] = frozenset(), settle: bool = True) -> Moved:
        """A straight move of one module in xy or in z (never both at once)."""
        if (xy is None) == (z is None):
            raise ValueError("a move is either xy or z")
        mo = self.sc.motion
        r0 = self.st.r[:, module].copy()
        r1 = r0.copy()
        if xy is not None:
            r1[:, :2] = xy
            vmax, a = speed or mo.xy_speed_mm_s, mo.xy_accel_mm_s2
        else:
            r1[:, 2] = z
            vmax, a = speed or mo.z_speed_mm_s, mo.z_accel_mm_s2
        r1 = self._hold(r0, r1, module)
        p1 = true_xy(self.truth, module, r1[:, :2]) if xy is not None else self.st.p_true[:, module]
        check_move(self.model, self.truth, self.st, module, r0, r1, p1, skip, self._refuser())
        r1 = self._hold(r0, r1, module)
        p1 = self._hold(self.st.p_true[:, module], p1, module)
        seg = motion.plan(r0, r1, vmax, a, v0, v1)
        return self._finish(module, seg, sense(self, module, seg, p1), p1, cat, settle=settle)

    def move_until(self, module: int, direction, max_len: float, speed: float, kind: int,
                   cat: str) -> tuple[np.ndarray, np.ndarray]:
        """Move in xy along `direction` at `speed` until the sniffer reports a switch
        of `kind` (ENTER or LEAVE); the controller then stops at the acceleration
        limit. Returns (found (B,), the latched reported xy of that switch (B, 2))."""
        mo = self.sc.motion
        r0 = self.st.r[:, module].copy()
        u = np.broadcast_to(np.asarray(direction, dtype=float), (self.st.batch, 2))
        r1 = r0.copy()
        r1[:, :2] = r0[:, :2] + u * max_len
        r1 = self._hold(r0, r1, module)
        p1 = true_xy(self.truth, module, r1[:, :2])
        check_move(self.model, self.truth, self.st, module, r0, r1, p1, refuse=self._refuser())
        r1 = self._hold(r0, r1, module)
        p1 = self._hold(self.st.p_true[:, module], p1, module)
        seg = motion.plan(r0, r1, speed, mo.xy_accel_mm_s2)
        sensed = sense(self, module, seg, p1)
        if sensed.sniff is None:  # no spot at its standoff (e.g. every trial refused): nothing to read
            lat = _NO_READING(self.st.batch, self.model.n_holes)
        else:
            _, lat = sensed.sniff
        found, idx = first(lat, kind)
        rows = np.arange(self.st.batch)
        t_stop = np.where(found, lat.t_latch[rows, idx, kind], seg.duration)
        s_stop = np.minimum(motion.s_at(seg, t_stop), seg.length)
        reading = lat.r_latch[rows, idx, kind]
        # the controller brakes from the latched instant at the acceleration limit:
        # the same line, so the events already solved stand; only their timing is
        # that of the shorter trapezoid (identical up to the latch once at speed)
        v = motion.speed_at_s(seg, s_stop)
        s_end = np.minimum(s_stop + v**2 / (2 * mo.xy_accel_mm_s2), seg.length)
        r_end = motion.point_at_s(seg, s_end)
        actual = motion.plan(r0, r_end, speed, mo.xy_accel_mm_s2)
        p_end = true_xy(self.truth, module, r_end[:, :2])
        self._finish(module, actual, retime(sensed, actual), p_end, cat)
        return found, reading

    def brake(self, module: int, here: np.ndarray, end: np.ndarray, v: np.ndarray, cat: str) -> None:
        """Stop from speed v along here -> end at the acceleration limit."""
        a = self.sc.motion.xy_accel_mm_s2
        brake = motion.plan(here, end, np.maximum(v, 1e-9), a, v, 0.0)
        p1 = true_xy(self.truth, module, end[:, :2])
        self._finish(module, brake, sense(self, module, brake, p1), p1, cat)
