"""The tracking controller with online regulation (``offboard fly --online``): it identifies the vehicle's
velocity loops while it flies and re-designs its gain on the current polytope (:mod:`rrlqr.online`).

Each control period, on the flight's 100 Hz path, only :meth:`OnlineTrackingController.update` runs: the
setpoint of ``u = u_ff + K x`` with the gain the blend applies now, plus a look at whether a proposal has
come back. The rest is done after the setpoint went out (:meth:`OnlineTrackingController.after_send`): the
recursive least-squares step of the period and, every ``redesign_every_s`` of tracking, a proposal
(:meth:`rrlqr.online.OnlineDesigner.propose`: the polytope of the current estimates, the design, the margin
check of the gain and of the blend). Where the proposal is computed:

* ``"process"`` (a real-time vehicle): in a separate process at the lowest priority, reached over a pipe
  (no thread in the flight's process: a proposal holds the interpreter for a few hundred ms, and a thread
  would delay the loop by as much). The result is applied in the first period after it arrived; one that
  comes back later than :data:`STALE_PROPOSAL_S` is refused.
* ``"inline"`` (a lockstep vehicle, a simulated campaign): at once, in the period it was asked for. The
  lockstep vehicle waits for the next setpoint, so nothing is late, and the flight is reproducible.

A refused proposal (no plausible estimate, a design that fails the margins on the current polytope, or a
blend point that does) leaves the applied gain as it is; the reason is kept and counted. The gains the
flight starts with were checked before arming as any gain is; each later one passes, on the polytope of the
moment, the floor (:data:`rrlqr.DEFAULT_REQUIREMENTS` or the command line's) and a tuned gain's margins as far
as the applied gain keeps them (:meth:`rrlqr.online.OnlineDesigner.switch_requirements`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import multiprocessing
import os
from collections import Counter
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from rrlqr.online import GainBlend, OnlineDesigner, Proposal
from rrlqr.vehicles import VehicleModel
from trajectories import Trajectory

from ._controller import ControlOutput, SetpointLimits, TrackingController

__all__ = ["EXECUTORS", "STALE_PROPOSAL_S", "OnlineTrackingController"]

#: Where proposals are computed (module documentation).
EXECUTORS = ("process", "inline")
#: A proposal that comes back later than this after it was asked for (s of trajectory time) is refused as
#: stale: the estimates it was built from are older than the estimator's memory allows to trust.
STALE_PROPOSAL_S = 5.0

def _design_worker(conn: Connection, designer: OnlineDesigner) -> None:
    """The design process: one proposal per request read from ``conn`` (``None`` ends it), each answered on
    ``conn``; at the lowest priority, so that the flight's own process and its period come first."""
    with contextlib.suppress(OSError):
        os.nice(19)
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        try:
            p = designer.propose(*request)
            # the model is not needed back (and is the largest part): its description says what it covered
            p = dataclasses.replace(p, model=None)
        except Exception as exc:
            p = Proposal(False, f"the design process failed: {exc!r}", None, None, None, None)
        conn.send(p)


class OnlineTrackingController(TrackingController):
    """:class:`TrackingController` whose gain follows the vehicle (module documentation).

    Parameters
    ----------
    vehicle : VehicleModel
        The model the flight starts from (setpoints in m/s); its structure (order and delay per axis) is
        what is identified, its design settings what is re-designed with.
    K : (m, n) array_like
        The gain applied at the start (checked before arming by the caller).
    trajectory : Trajectory
    designer : OnlineDesigner
        For ``vehicle``, with the requirements every later gain must meet and the online settings.
    executor : {"process", "inline"}
        Where proposals are computed (module documentation).
    limits, origin_ned_m, hold_gain_1_s
        As :class:`TrackingController`.

    Attributes
    ----------
    estimator : rrlqr.online.RecursiveEstimator
    blend : rrlqr.online.GainBlend
    proposals : list of (float, Proposal)
        Every proposal with the trajectory time at which it was applied or refused, s.
    """

    def __init__(self, vehicle: VehicleModel, K: np.ndarray, trajectory: Trajectory, *,
                 designer: OnlineDesigner, executor: str = "process", limits: SetpointLimits | None = None,
                 origin_ned_m: np.ndarray | None = None, hold_gain_1_s: float = 1.0) -> None:
        super().__init__(vehicle, K, trajectory, limits=limits, origin_ned_m=origin_ned_m,
                         hold_gain_1_s=hold_gain_1_s)
        if executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
        if tuple(designer.layout.states) != tuple(self.layout.states):
            raise ValueError("the designer is for another model's states")
        self.designer = designer
        self.settings = designer.settings
        self.executor = executor
        self.estimator = designer.estimator()
        self.blend = GainBlend(self.K, self.settings.blend_s)
        self.proposals: list[tuple[float, Proposal]] = []
        # the design process and our end of its pipe: no thread in this process, so nothing here competes
        # with the flight's loop for the interpreter
        self._worker: multiprocessing.process.BaseProcess | None = None
        self._dying: multiprocessing.process.BaseProcess | None = None  # killed by _stop, reaped by close
        self._conn: Connection | None = None
        self._pending = False
        self._pending_t = 0.0  # trajectory time the pending proposal was asked for
        self._t = 0.0  # trajectory time of the latest tracking period (before tracking: 0)
        self._tracking = False
        self._v_now: np.ndarray | None = None
        self._sp_prev: np.ndarray | None = None  # the setpoint (model axes) sent in the period before
        self._sp_now: np.ndarray | None = None
        self._next_design_t = self.settings.redesign_every_s
        #: Why online regulation stopped in flight ("" while it runs): the applied gain then stays.
        self.stopped = ""

    # -- the process that computes proposals -----------------------------------------------------------------
    def start(self) -> None:
        """Start the design process (``"process"``) and wait until it has computed one proposal (its start-up
        and imports are then done before the flight, not in it). Idempotent; ``"inline"``: nothing."""
        if self.executor != "process" or self._worker is not None:
            return
        ctx = multiprocessing.get_context("forkserver")
        self._conn, theirs = ctx.Pipe()
        self._worker = ctx.Process(target=_design_worker, args=(theirs, self.designer), daemon=True,
                                   name="online-design")
        self._worker.start()
        theirs.close()
        est = self.estimator
        self._conn.send((est.thetas, est.covariances, self.K))
        if not self._conn.poll(60.0):
            self.close()
            raise ValueError("the online design process computed no proposal within 60 s: not flying "
                             "--online on this machine")
        self._conn.recv()

    def close(self, *, wait: bool = True) -> None:
        """Stop the design process (a proposal in progress is dropped). ``wait=False`` (from the 100 Hz
        path) kills it without waiting; a later ``close()`` reaps it."""
        conn, worker = self._conn, self._worker if self._worker is not None else self._dying
        self._conn = self._worker = self._dying = None
        self._pending = False
        if conn is not None:
            with contextlib.suppress(OSError, ValueError):
                conn.send(None)
            conn.close()
        if worker is not None and not wait:
            worker.kill()
            self._dying = worker
        elif worker is not None:
            worker.join(timeout=1.0)
            if worker.is_alive():
                worker.kill()
                worker.join(timeout=1.0)

    # -- the 100 Hz path -------------------------------------------------------------------------------------
    def update(self, t_s: float, measured: np.ndarray) -> ControlOutput:
        """:meth:`TrackingController.update` with the gain the blend applies at ``t_s`` (s); the estimator
        learns only while tracking (the trajectory time moving forward)."""
        t = float(t_s) - self.start_time_s
        self._tracking = t > self._t
        if self._tracking:
            self._t = t
            if self._pending and self._conn is not None and self._conn.poll():
                self._apply(t)
            self.K = self.blend.at(t)
        out = super().update(t_s, measured)
        self._v_now = np.asarray(measured, dtype=float)[self._axes]
        self._sp_prev, self._sp_now = self._sp_now, out.setpoint.as_array()[self._axes]
        return out

    def _apply(self, t: float) -> None:
        self._pending = False
        try:
            assert self._conn is not None
            p = self._conn.recv()
        except Exception as exc:  # the process died: the applied gain stays, and so does it
            self._stop(f"the design process failed: {exc!r}")
            return
        if t - self._pending_t > STALE_PROPOSAL_S:
            p = dataclasses.replace(p, accepted=False, reason=f"stale: came back {t - self._pending_t:.2f} s "
                                    "after it was asked for, on estimates that have moved on")
        self._take(t, p)

    def _take(self, t: float, p: Proposal) -> None:
        self.proposals.append((t, p))
        if p.accepted and p.stages:
            self.blend.start(t, p.stages)

    def _stop(self, why: str) -> None:
        """End online regulation for the rest of the flight: the gain applied now stays (a blend in progress
        finishes through its checked steps)."""
        self.stopped = why
        self.proposals.append((self._t, Proposal(False, why, None, None, None, None)))
        self.close(wait=False)  # on the 100 Hz path: no join here, the flight's own close() reaps it

    # -- after the setpoint went out -------------------------------------------------------------------------
    def after_send(self, fresh: bool = True) -> None:
        """The estimator's step of this period and, when due, the next proposal (module documentation).

        ``fresh``: the period answered a new sample (a period without one is a gap for the estimator).
        Nothing raised here reaches the flight: a failure stops online regulation and keeps the gain.
        """
        if self.stopped or not self._tracking:
            return
        try:
            self._learn_and_propose(fresh)
        except Exception as exc:
            self._stop(f"online regulation failed: {exc!r}")

    def _learn_and_propose(self, fresh: bool) -> None:
        if not fresh:
            self.estimator.gap()
            return
        if self._v_now is None or self._sp_prev is None:
            return
        self.estimator.update(self._v_now, self._sp_prev)
        t = self._t
        if t < self._next_design_t or self._pending or self.blend.fraction(t) < 1.0:
            return
        self._next_design_t = t + self.settings.redesign_every_s
        args = (self.estimator.thetas, self.estimator.covariances, self.blend.target)
        if self.executor == "inline":
            self._take(t, self.designer.propose(*args))
        elif self._conn is not None:
            self._pending_t = t
            self._conn.send(args)
            self._pending = True

    # -- the log and the summary -----------------------------------------------------------------------------
    @property
    def log_columns(self) -> tuple[str, ...]:
        """Columns this controller adds to the flight log: per axis its coefficients and their standard
        deviations (with the confidence of the settings they give the current polytope), the excitation flag
        and the prediction error's standard deviation; the proposals so far and accepted; the fraction of the
        current blend; the applied gain's margins (gain margin low and high, delay margin in periods,
        spectral radius, of the last accepted proposal's target on its polytope; during a blend the gain
        flown is one of its checked steps); the applied gain ``K`` by entry."""
        cols = []
        for st in self.estimator.structures:
            cols += [f"online_{st.axis}_theta{i}" for i in range(st.n_coefficients)]
            cols += [f"online_{st.axis}_sd{i}" for i in range(st.n_coefficients)]
            cols += [f"online_{st.axis}_excited", f"online_{st.axis}_noise_sd"]
        cols += ["online_proposals", "online_accepted", "online_blend", "online_gain_margin_low",
                 "online_gain_margin_high", "online_delay_margin_steps", "online_radius"]
        lay = self.layout
        cols += [f"online_K_{i}_{s}" for i in lay.inputs for s in lay.states]
        return tuple(cols)

    def log_values(self) -> list[float]:
        """The values of :attr:`log_columns` now."""
        est = self.estimator
        vals: list[float] = []
        for a, (th, C) in enumerate(zip(est.thetas, est.covariances, strict=True)):
            vals += [*map(float, th), *map(float, np.sqrt(np.diag(C))), float(est.excited[a]),
                     float(est.noise_sd[a])]
        accepted = [p for _, p in self.proposals if p.accepted]
        m = accepted[-1].margins if accepted else None
        vals += [float(len(self.proposals)), float(len(accepted)), self.blend.fraction(self._t)]
        vals += ([m.gain_margin_low, m.gain_margin_high, float(m.delay_margin_steps), m.spectral_radius]
                 if m is not None else [math.nan] * 4)
        vals += [float(v) for v in self.K.ravel()]
        return vals

    def record(self) -> dict[str, Any]:
        """What the online regulation did (the summary's ``online``): whether it stopped in flight (why) and
        whether a proposal was still being computed when the flight ended (dropped); proposals, accepted,
        refusals by
        reason, switches, per axis the last estimate (coefficients and their covariance, static gain, time
        constant in s) and the updates made, the last
        accepted gain's margins and the time a proposal took (median and largest, s)."""
        from rrlqr.identify import static_gain, time_constant_s

        est = self.estimator
        accepted = [p for _, p in self.proposals if p.accepted]
        refused = Counter(p.reason.split(":")[0] for _, p in self.proposals if not p.accepted)
        times = [p.elapsed_s for _, p in self.proposals]
        axes = {}
        for a, (st, th, C) in enumerate(zip(est.structures, est.thetas, est.covariances, strict=True)):
            axes[st.axis] = {"theta": th.tolist(), "covariance": C.tolist(),
                             "gain": static_gain(th, st.order),
                             "time_constant_s": time_constant_s(th, st.order, est.dt),
                             "updates": int(est.updates[a]), "skipped_outliers": int(est.skipped[a]),
                             "noise_sd": float(est.noise_sd[a])}
        last = accepted[-1].margins if accepted else None
        return {"executor": self.executor, "stopped": self.stopped or None,
                "pending_at_end": bool(self._pending),
                "proposals": len(self.proposals), "accepted": len(accepted),
                "refused": dict(refused), "switches": self.blend.switches, "axes": axes,
                "last_margins": None if last is None else last.as_dict(),
                "last_polytope": accepted[-1].description if accepted else None,
                "proposal_time_s": {"median": float(np.median(times)) if times else None,
                                    "max": float(max(times)) if times else None}}

    def describe(self) -> str:
        """One line of :meth:`record` for the text summary."""
        r = self.record()
        parts = [f"{r['proposals']} proposal(s), {r['accepted']} accepted, {r['switches']} switch(es)"]
        if r["stopped"]:
            parts.append(f"STOPPED in flight, the gain applied then kept: {r['stopped']}")
        if r["refused"]:
            parts.append("refused: " + ", ".join(f"{k} x{v}" for k, v in r["refused"].items()))
        parts.append("; ".join(f"{a} gain {d['gain']:.3f} tau {d['time_constant_s']:.3f} s "
                               f"({d['updates']} updates)" for a, d in r["axes"].items()))
        return "; ".join(parts)
