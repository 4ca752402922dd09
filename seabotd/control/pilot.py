"""The depth pilot: estimation and control for one pressure reading, as pure code.

The daemon's 5 Hz task and the benchmark's bare loop both drive this one object, so
what is measured is what flies. No I/O, no clock: time comes in as an argument.
"""

from __future__ import annotations

import math

from seabotd.config import ControlConfig, EstimationConfig, FloatConfig
from seabotd.control.controller import Command, DepthController
from seabotd.estimation.depth import DEEP_M, SURFACE_MAX_PA, SurfaceReference, depth_m
from seabotd.estimation.ekf import DepthEkf
from seabotd.messages import DepthEstimate, PistonCommand
from seabotd.mission.plan import Target

GROUND_STILL_M = 0.02
"""Readings within this of each other: the float is not moving."""
GROUND_STILL_S = 5.0
GROUND_WAS_MOVING_S = 5.0
"""The stillness began abruptly: the readings before it moved by `GROUND_STILL_M` in
less than this (4 mm/s or faster), unlike a float that starts a descent from a stop."""
GROUND_WANTS_M = 0.1
GROUND_VOLUME_M3 = 5e-6
"""The piston went this far in (5 mL heavier) since the float stopped."""
GROUND_IN_STOP_S = 10.0
"""At its in-stop and still this long, wanting deeper: resting, however it got there."""
GROUND_STOP_TICKS = 10
GROUND_HOLD_S = 10.0
"""Resting, the held estimate stays valid this long without a reading: the float
cannot sink through the bottom, and leaves it only when the piston lifts it off."""

PISTON_FRESH_S = 1.0
"""A piston report this old or younger says where the piston is (five of its periods)."""
UNDER_WATER_MODES = frozenset(("descend", "control", "hold"))
"""The controller's modes below the surface: from one of them, "surface" is a rise."""


class DepthPilot:
    """Estimation and control for each reading; `grounded` tells when the float rests
    on the bottom (there eq. 18 does not hold: the EKF is pinned to the readings and
    keeps V0 and chi, as at the surface, so a landing teaches it nothing false)."""

    def __init__(self, flt: FloatConfig, est: EstimationConfig, ctl: ControlConfig) -> None:
        self.flt = flt
        self.ctl = ctl
        self.rho_g = flt.water_density_kg_m3 * flt.gravity_m_s2
        self.ekf = DepthEkf(flt.a, flt.b, est)
        self.controller = DepthController(flt, ctl)
        self.surface_ref = SurfaceReference(est.surface_samples, est.surface_still_pa_s)
        self._last_t: float | None = None
        self._surface_since = -math.inf  # the float is assumed at rest at the surface at start
        self._last_reading_s = -math.inf
        self._still: tuple[float, float, float, int] | None = None
        """(since, depth, V_m, re-locks of the EKF) at the start of the current run of
        readings that agree."""
        self._was_moving = False
        self._rising = False
        """On the way up from a dive, the piston out (`UNDER_WATER_MODES` to "surface"),
        until a reading near the surface."""
        self.grounded = False
        self._contradicted = False
        """At the surface, the readings said `DEEP_M` or deeper while a fix said up."""
        self._rest_z = math.nan  # where the float came to rest on the bottom
        self._in_stop_m3 = (
            -(flt.piston_stroke_ticks - GROUND_STOP_TICKS) * flt.piston_tick_volume_m3
        )

    def _ground(self, time_s: float, z: float, v_m: float, target_m: float) -> bool:
        """Whether the float rests on the bottom: it stopped abruptly while descending
        and stays still although it wants to go deeper, and either its piston went in
        or the estimate, which predicted it sinking on, had to re-lock onto the
        readings; or it stays still at its in-stop.

        The re-lock is the evidence when readings are lost: in each gap the estimate
        sank on, the readings refuted it, the estimate went invalid and the piston went
        out, so it never went 5 mL in and the float was never found resting (45 % of
        the transfers lost: the piston moving 44-76 % of the time on the bottom)."""
        still = self._still
        relocks = self.ekf.reacquired
        if self.grounded:
            # Resting stays resting while the readings stay where it came to rest (the
            # run's first reading may be one taken just before the touchdown: judged
            # against it, 2 cm of noise and settling ended the rest for good).
            wants = target_m > z + GROUND_WANTS_M
            if wants and abs(z - self._rest_z) <= GROUND_STILL_M:
                return True
            self._was_moving = wants  # settled deeper: still on the bottom, once still
            self._still = (time_s, z, v_m, relocks)
            return False
        if still is None or abs(z - still[1]) > GROUND_STILL_M:
            # Moving down: a float turning back from a rise to sink on is not landing
            # (one braking at 2.6 m after a spell of late readings was found resting
            # there, and its estimate held still while it sank on).
            self._was_moving = (
                still is not None and z > still[1] and time_s - still[0] < GROUND_WAS_MOVING_S
            )
            self._still = (time_s, z, v_m, relocks)
            return False
        since, _, v_start, relocks_start = still
        if target_m <= z + GROUND_WANTS_M:
            return False
        still_s = time_s - since
        if v_m <= self._in_stop_m3:
            resting = still_s >= GROUND_IN_STOP_S
        else:
            resting = (
                self._was_moving
                and still_s >= GROUND_STILL_S
                and (v_start - v_m >= GROUND_VOLUME_M3 or relocks > relocks_start)
            )
        if resting:
            self._rest_z = z
        return resting

    def resume(self, time_s: float, surface_pa: float, pressure_pa: float, v_m: float) -> float:
        """Take up a dive after a restart: the surface pressure measured before it, the
        float where `pressure_pa` says, the piston where it is (`v_m`). Below the
        transition depth the controller regulates at once; shallower, it goes on
        descending; at the surface nothing changes. Returns the depth."""
        ref = self.surface_ref
        ref.pressure_pa, ref.measured, ref.settled = surface_pa, True, True
        z = depth_m(pressure_pa, surface_pa, self.rho_g)
        if z < self.ctl.surface_depth_m:
            return z
        self.ekf.start_at(z)
        ctl = self.controller
        ctl.mode = "control" if z >= self.ctl.transition_depth_m else "descend"
        ctl.volume_m3 = v_m
        ctl.setpoint_ticks = round(-v_m / ctl.tick)
        self._surface_since = math.nan
        self._last_reading_s = time_s
        self._last_t = time_s
        return z

    def step(
        self,
        time_s: float,
        pressure_pa: float | None,
        v_m: float,
        target: Target,
        afloat: bool = False,
        piston_age_s: float = 0.0,
        emergency: bool = False,
    ) -> tuple[DepthEstimate, PistonCommand]:
        """One step: `pressure_pa` is None when no trustworthy reading arrived; `afloat`:
        a fresh GNSS fix says the float is at the surface, whatever the readings say
        (the surface pressure is then measured again, wherever the readings are);
        `piston_age_s`: how old the piston report `v_m` comes from is; `emergency`:
        safety overrides control (the float goes wherever a failed device takes it).
        A way up is estimated as under water only with a piston report at most
        `PISTON_FRESH_S` old and no emergency; otherwise it is pinned to its readings,
        as at the surface."""
        dt = 0.0 if self._last_t is None else max(0.0, time_s - self._last_t)
        self._last_t = time_s
        ekf = self.ekf
        ctl = self.controller
        dive = target.phase == "dive"
        mode = ctl.mode
        rising = self._rising and mode == "surface"
        z_meas = math.nan
        resting = mode in ("surface", "wait")
        near = False
        if pressure_pa is not None:
            self._last_reading_s = time_s
            z_rel = depth_m(pressure_pa, self.surface_ref.pressure_pa, self.rho_g)
            # Before its first surface pressure the float knows the air only to the
            # weather (96-105 kPa, not the standard atmosphere's 101.3): any reading a
            # surface can give is taken; later surfacings are judged by the last one.
            # A fix says up too: an offset the sensor took at the surface (0.3 m, with
            # fixes all along) was dived with, and the 3 m stop held at 2.7 m, exit 0.
            # Not beyond DEEP_M: that is a sensor gone wrong (safety's
            # `pressure_contradicted`), not one to dive on.
            near = (afloat and z_rel < DEEP_M) or (
                z_rel < self.ctl.surface_depth_m
                if self.surface_ref.measured
                else pressure_pa < SURFACE_MAX_PA
            )
        # On the way up with the piston out the float is still under water, where eq.
        # 18 holds: it is estimated as at depth (its velocity, and readings judged by
        # the gate) until a reading puts it near the surface. Pinned to every reading
        # from the moment the piston was sent out, the estimate said the float still,
        # and followed a 1 m offset that appeared then for 50 s, valid. A fix says up.
        # Not with the piston unknown (its board silent): predicted with where it last
        # was, the rise was off by a centimetre, valid. Nor in an emergency: a float
        # sinking on a jammed piston hit the bottom, and the prediction was 9 mm off.
        rising = (
            rising and not near and not afloat and piston_age_s <= PISTON_FRESH_S and not emergency
        )
        at_surface = mode in ("surface", "wait", "sink") and not rising
        if not at_surface:
            self._surface_since = math.nan
        if pressure_pa is not None:
            # The settling clock starts when the float reaches the surface, not when it
            # is told to go there: the surface pressure is read only once it rests there.
            if resting and math.isnan(self._surface_since) and near:
                self._surface_since = time_s
                self.surface_ref.restart()
            # Only at rest: once sinking (the piston going in) the last window stands.
            if resting and time_s - self._surface_since >= self.ctl.surface_settle_s and near:
                self.surface_ref.add(time_s, pressure_pa)
            z_meas = depth_m(pressure_pa, self.surface_ref.pressure_pa, self.rho_g)
        # Without a measured surface pressure a reading gives no depth worth trusting.
        usable = pressure_pa is not None and self.surface_ref.measured
        blind = False
        contradicted = math.nan
        if at_surface:
            self.grounded = False
            # A fresh fix says the float is up: a reading `DEEP_M` or deeper is a sensor
            # gone wrong. Held to it once its readings agreed with each other (past the
            # surface gate), the estimate said 1 m deep, valid, for the 6 s safety took
            # to name the sensor; it is handed to safety instead, not built on.
            # So it stays, at the surface, until a reading comes back shallower (a fix
            # missed for a second let the estimate re-lock onto the offset).
            if usable and (afloat or self._contradicted) and z_meas >= DEEP_M:
                contradicted = z_meas
            refused = contradicted >= DEEP_M
            self._contradicted = refused or (self._contradicted and not usable)
            if not usable or refused or not ekf.hold(time_s, max(0.0, z_meas)):
                ekf.coast(dt)
            # Never sink blind: without a fresh trustworthy reading and a measured surface
            # pressure the float waits at the surface with the piston out.
            blind = dive and (
                time_s - self._last_reading_s > self.ctl.pressure_stale_s
                or not self.surface_ref.measured
                or refused
            )
        else:
            self._contradicted = False
            if usable:
                self.grounded = dive and self._ground(time_s, z_meas, v_m, target.depth_m)
            elif not (dive and target.depth_m > ekf.x[1] + GROUND_WANTS_M):
                self.grounded = False  # (a missed reading leaves a resting float resting)
            if self.grounded:
                if usable:
                    ekf.hold(time_s, z_meas, GROUND_HOLD_S)
                else:
                    ekf.rest(dt)
            else:
                ekf.predict(v_m, dt)
                if not usable or not ekf.update(time_s, z_meas):
                    ekf.unobserved(dt)
        dz, z, v0, chi = ekf.x
        if at_surface and blind:
            cmd, departure = ctl.surface("wait"), None
        else:
            cmd, departure = ctl.step(
                dt,
                dive,
                dz,
                z,
                v_m,
                v0,
                chi,
                ekf.valid,
                target.depth_m,
                target.limit_velocity_m_s,
            )
        if departure is not None:
            ekf.observe_v0(departure.v0_m3, departure.sigma_m3)
            # The descent on V0 as fused: on the first dive the observation's, on later
            # ones weighed against what the last stops taught. From the observation
            # alone, a float whose piston board lost a third of its transfers left the
            # surface on the wrong foot each time (the piston behind its reports), its
            # descent floated, and it never dived again (sink-descend for 1200 s).
            cmd = ctl.descend_from(ekf.x[2])
            ekf.hold(time_s, z)
        self._rising = cmd.mode == "surface" and (rising or mode in UNDER_WATER_MODES)
        dz, z, v0, chi = ekf.x
        p = ekf.p
        estimate = DepthEstimate(
            time_s=time_s,
            depth_m=z,
            velocity_m_s=dz,
            v0_m3=v0,
            chi_m2=chi,
            valid=ekf.valid,
            depth_var_m2=p[1][1],
            velocity_var_m2_s2=p[0][0],
            v0_var_m6=p[2][2],
            chi_var_m4=p[3][3],
            innovation_m=ekf.last_innovation,
            rejected=ekf.rejected,
            grounded=self.grounded,
            contradicted_m=contradicted,
        )
        return estimate, _to_message(time_s, cmd)


def _to_message(time_s: float, cmd: Command) -> PistonCommand:
    return PistonCommand(
        time_s=time_s,
        setpoint_ticks=cmd.setpoint_ticks,
        volume_m3=cmd.volume_m3,
        rate_m3_s=cmd.rate_m3_s,
        mode=cmd.mode,
    )
