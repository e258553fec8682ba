"""Integral back-stepping adaptive control with dual LuGre observers (plant_emulator/MODEL.md §6).

Two forms share the design of step 1 (integral tracking) and of the observers and adaptive laws:

- ``form: speed`` (the rig: the drive runs its own speed loop, CiA-402 CSV). Step 2 asks for a load
  pressure p_d; step 3 turns it into the motor speed that makes that pressure, through the circuit's
  continuity equation, with a command filter for ṗ_d (dynamic-surface control).
- ``form: torque`` (CiA-402 CST): the rigid reduced model in rudder coordinates, K·u = Ĵ·α̇1 + … .

The practical rules of §6.4 are parameters, each with a test that fails without it: exact observer
update, σ1 terms dropped (or tapered), projection plus σ-modification, tracking prefilter, command
filter. ``lugre_ff`` is this controller with adaptation off (the ablation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from bench.config import GearSpec
from bench.controllers.base import Command, ControllerContext, Measurement, Setpoint
from bench.controllers.common import (
    FrictionModel,
    LugreObserver,
    RudderSpeedEstimator,
    TrackingFilter,
    adapt,
    load_friction,
)
from drivers.cia402 import MODE_CST, MODE_CSV
from drivers.units import RPM_TO_RAD_S
from drivers.yamlconfig import ranged


@dataclass(frozen=True)
class IbacParams:
    form: Literal["speed", "torque"] = "speed"
    friction: Any = "friction/identified-{preset}.yaml"  # a friction file (path) or inline values
    k1: float = ranged(10.0, 0.0, 1000.0, "1/s")
    ki: float = ranged(10.0, 0.0, 1e5, "1/s²")
    k2: float | None = None  # N·m·s/rad; default 2500 (speed) or 50·J_eq (torque)
    k3: float = ranged(100.0, 0.0, 1e5, "pressure loop gain as a multiple of C_h, 1/s (speed form)")
    prefilter_rad_s: float = ranged(80.0, 0.0, 1000.0, "tracking filter ω_f (0 = off)")
    rate_limit_rad_s: float = ranged(0.18, 0.001, 10.0, "rudder speed limit of the filtered reference")
    accel_limit_rad_s2: float = ranged(
        5.0, 0.0, 1000.0, "rudder acceleration limit of the filtered reference (0 = none)"
    )
    command_filter_s: float = ranged(0.01, 0.0, 1.0, "τ_f of the p_d command filter (0 = raw differencing)")
    rho0: float = ranged(1e-3, 0.0, 10.0)
    rho1: float = ranged(1e-3, 0.0, 10.0)
    observer: Literal["exact", "euler"] = "exact"
    feedforward_speed: Literal["auto", "reference", "estimate"] = "auto"  # auto: see feedforward_loop_gain
    sign_width_rad_s: float = ranged(
        0.0, 0.0, 10.0, "ω_ε: on the reference, friction as Tss(θ̇_d)·tanh(θ̇_d/ω_ε) (0 = the bristle observer)"
    )
    breakaway_speed_rad_s: float = ranged(
        0.0,
        0.0,
        1.0,
        "ω_b: below this estimated rudder speed the rudder is stuck and Ts is fed forward (0 = off)",
    )
    breakaway_s: float = ranged(0.1, 1e-3, 1.0, "τ_b: the breakaway feedforward's rise and release time")
    sigma1_feedforward: bool = False
    sigma1_taper_rad_s: float = ranged(0.0, 0.0, 10.0, "ω_d of σ1(ω) when the σ1 terms are fed forward")
    adapt: bool = True
    gamma_theta: float = ranged(0.01, 0.0, 100.0)
    gamma_load: float = ranged(1e4, 0.0, 1e9)
    gamma_j: float = ranged(0.0, 0.0, 1e9)
    gamma_b: float = ranged(0.0, 0.0, 1e12)
    leakage: float = ranged(0.15, 0.0, 100.0, "σ-modification, 1/s")
    projection: bool = True
    theta_bounds: tuple[float, ...] = (0.2, 3.0)
    load_bound_nm: float = ranged(5000.0, 0.0, 1e6)
    inertia: float | None = None  # kg·m², default from the nameplate (J_m or J_eq)
    speed_limit_rpm: float | None = None


STUCK_DWELL_S = 0.02  # |ω̂| below ω_b this long is stuck: ω̂ passes through 0 at every reversal while sliding
SLIDING_FACTOR = 5.0  # sliding again above 5·ω_b


class IbacController:
    def __init__(self, params: IbacParams, context: ControllerContext) -> None:
        self.params = params
        self.gear = gear = context.gear
        self.friction: FrictionModel = load_friction(params.friction, context.base_dir, context.preset)
        self.mode = MODE_CSV if params.form == "speed" else MODE_CST
        self.ratio = gear.ratio
        self.q_p = gear.pump_m3_rad
        self.d_m = gear.vane_displacement_m3_rad
        self.c_h = gear.capacitance_m3_pa
        self.c_t = gear.leakage_m3_s_pa
        eta = gear.pump_efficiency
        self.j_eq = gear.rudder_inertia_kg_m2 + eta * gear.motor_inertia_kg_m2 / self.ratio**2
        self.k_torque = eta / self.ratio  # rudder N·m per motor N·m
        omega_h = math.sqrt(self.d_m**2 / (self.c_h * gear.rudder_inertia_kg_m2))  # the oil's hydraulic mode
        # the command filter differentiates p_d no faster than the oil follows (§6.4 rule 11): τ_f ≥ 1/ω_h
        self.command_filter_s = (
            max(params.command_filter_s, 1 / omega_h) if params.command_filter_s > 0 else 0.0
        )
        self.on_reference = params.feedforward_speed == "reference" or (
            params.feedforward_speed == "auto"
            and feedforward_loop_gain(gear, self.friction, max(self.command_filter_s, context.period_s))
            >= 1.0
        )
        if params.form == "speed":
            self.j0 = params.inertia or gear.rudder_inertia_kg_m2
            self.k2 = params.k2 if params.k2 is not None else 2500.0
        else:
            self.j0 = params.inertia or self.j_eq
            # the rigid model holds well below the hydraulic mode only (§6.4 rule 9): 50 1/s, or ω_h/5 on a soft gear;
            # ω_h/12 with the smooth-sign feedforward, which has no overshoot to make up for with gain (rule 13)
            smooth = params.sign_width_rad_s > 0 and self.on_reference
            self.k2 = (
                params.k2 if params.k2 is not None else min(50.0, omega_h / (12 if smooth else 5)) * self.j_eq
            )
        self.speed_limit = (params.speed_limit_rpm or context.speed_limit_rpm) * RPM_TO_RAD_S
        self.torque_limit = context.torque_limit_nm
        self.filter = TrackingFilter(
            params.prefilter_rad_s, params.rate_limit_rad_s, params.accel_limit_rad_s2
        )
        self.speed = RudderSpeedEstimator(gear)
        # the stiction feedforward acts with the smooth sign on the reference only (rules 13 and 14)
        self.breakaway = (
            params.breakaway_speed_rad_s > 0 and params.sign_width_rad_s > 0 and self.on_reference
        )
        # what the oil spring D_m²/C_h throws the rudder when the breakaway's excess Ts − Tc is released
        self.throw = (self.friction.ts - self.friction.tc) * self.c_h / self.d_m**2
        self.observer = LugreObserver(
            self.friction, params.rho0, params.rho1, exact=params.observer == "exact"
        )
        self.reset()

    def reset(self) -> None:
        self.filter.reset()
        self.speed.reset()
        self.observer.reset(at_rest_under=self.friction.load_torque)
        self.chi = 0.0
        self.theta_f = 1.0
        self.load = self.friction.load_torque
        self.j = self.j0
        self.b = self.friction.sigma2
        self.p_bar: float | None = None
        self.p_prev: float | None = None
        self._saturated = 0
        self.stuck = True  # a run starts at rest (rule 6)
        self.still_s = 0.0
        self.breakaway_weight = 0.0
        self._last: dict[str, float] = {}

    def update(self, dt: float, ref: Setpoint, meas: Measurement) -> Command:
        p = self.params
        theta_d, dtheta_d, ddtheta_d = self.filter.update(ref, dt)
        w, p_l = self.speed.update(meas, dt)
        e1 = theta_d - math.radians(meas.angle_deg)
        if self._saturated == 0 or self._saturated * e1 < 0:  # integral anti-windup
            self.chi += e1 * dt
        alpha1 = dtheta_d + p.k1 * e1 + p.ki * self.chi
        e2 = alpha1 - w
        dalpha1 = ddtheta_d + p.k1 * (dtheta_d - w) + p.ki * e1
        w_ff = (
            dtheta_d if self.on_reference else w
        )  # the friction model's speed: plant_emulator/MODEL.md §6.4 rule 7
        fr = self.friction
        if self.breakaway:
            self._update_breakaway(w, dtheta_d, e1, dt)
        phi, load = self.friction_feedforward(dtheta_d)
        if p.sigma1_feedforward:
            sigma1 = fr.sigma1 * (
                math.exp(-((w_ff / p.sigma1_taper_rad_s) ** 2)) if p.sigma1_taper_rad_s > 0 else 1.0
            )
            phi += sigma1 * (w_ff - fr.rate(w_ff) * self.observer.z1)
        torque = (
            self.j * dalpha1 + e1 + self.k2 * e2 + self.b * w_ff + self.theta_f * phi + load
        )  # rudder N·m
        if p.form == "speed":
            command, raw = self._speed_command(torque, w, p_l, e2, dt)
        else:
            raw = torque / self.k_torque
            # in CST nothing else bounds the motor speed (measured: 8000 rpm on the soft paper gear, the low side
            # cavitating): the torque that drives further falls to 0 over the last 10 % below the speed limit, and
            # beyond it the motor is braked (the chamber pressure back-drives the pump: 3715 rpm with no torque)
            motor = meas.motor_speed_rpm * RPM_TO_RAD_S
            margin = (self.speed_limit - abs(motor)) / (0.1 * self.speed_limit)
            limit = self.torque_limit * (max(0.0, min(1.0, margin)) if raw * motor > 0 else 1.0)
            torque_nm = max(-limit, min(limit, raw))
            if margin < 0:  # over the limit: brake in proportion, the whole torque at 10 % over
                torque_nm = -math.copysign(self.torque_limit * min(1.0, -margin), motor)
            command = Command(torque_nm=torque_nm)
            self._saturated = 1 if raw > limit else -1 if raw < -limit else 0
        self.observer.update(w_ff, e2, dt)
        # no adaptation that would drive a saturated command further (§6.4 rule 8), as the integral's anti-windup
        if p.adapt and (self._saturated == 0 or self._saturated * e2 < 0):
            self._adapt(e2, phi, dalpha1, w, dt)
        self._last = {
            "ibac_theta_f": self.theta_f,
            "ibac_load_nm": self.load,
            "ibac_z0_urad": self.observer.z0 * 1e6,
            "ibac_speed_est_deg_s": math.degrees(w),
            "ibac_e2_deg_s": math.degrees(e2),
        }
        if self.breakaway:
            self._last["ibac_breakaway"] = self.breakaway_weight
        return command

    def friction_feedforward(self, dtheta_d: float) -> tuple[float, float]:
        """The friction and the load fed forward, rudder N·m: the bristle observer's σ0·ẑ0 and T̂_L, or on the
        reference with ω_ε > 0 a static map of its speed with a smooth sign, the seals holding the load at rest
        (plant_emulator/MODEL.md §6.4 rule 13): the bristle state frozen at the breakaway deflection when the
        reference stops pushed the rudder through the target (lugre_ff +step overshoot 39 %)."""
        width = self.params.sign_width_rad_s
        if self.on_reference and width > 0:
            fr = self.friction
            moving = math.tanh(dtheta_d / width)
            # with the breakaway feedforward the Stribeck excess Ts − Tc only while stuck (rule 14)
            steady = (
                fr.tc + self.breakaway_weight * (fr.ts - fr.tc) if self.breakaway else fr.steady(dtheta_d)
            )
            return steady * moving, self.load * abs(moving)
        return self.friction.sigma0 * self.observer.z0, self.load

    def _update_breakaway(self, w: float, dtheta_d: float, e1: float, dt: float) -> None:
        """The stuck state and the weight of the breakaway feedforward (plant_emulator/MODEL.md §6.4 rule 14): stuck
        once |ω̂| stayed below ω_b for the dwell, sliding again above 5·ω_b (beyond what the reference asks, so a
        throw); the weight rises to 1 with τ_b while stuck with the reference one oil-spring throw ahead in its
        direction of motion, and falls back with τ_b, never following ω̂ within a period (rule 7)."""
        wb = self.params.breakaway_speed_rad_s
        self.still_s = self.still_s + dt if abs(w) < wb else 0.0
        if abs(w) > SLIDING_FACTOR * wb:
            self.stuck = False
        elif self.still_s >= STUCK_DWELL_S:
            self.stuck = True
        lagging = e1 * math.copysign(1.0, dtheta_d) > self.throw
        target = 1.0 if self.stuck and lagging else 0.0
        self.breakaway_weight += (target - self.breakaway_weight) * min(1.0, dt / self.params.breakaway_s)

    def _speed_command(
        self, torque: float, w: float, p_l: float, e2: float, dt: float
    ) -> tuple[Command, float]:
        p = self.params
        p_d = torque / self.d_m
        if self.command_filter_s > 0:
            if self.p_bar is None:
                self.p_bar = p_l
            dp_d = (p_d - self.p_bar) / self.command_filter_s
            self.p_bar += dt * dp_d
            target = self.p_bar
        else:  # raw differencing of p_d (what the command filter avoids)
            dp_d = 0.0 if self.p_prev is None else (p_d - self.p_prev) / dt
            self.p_prev = p_d
            target = p_d
        e3 = target - p_l
        flow = self.c_h * dp_d + self.d_m * w + self.c_t * p_l + p.k3 * self.c_h * e3 + self.d_m * e2
        motor = flow / self.q_p
        self._saturated = 1 if motor > self.speed_limit else -1 if motor < -self.speed_limit else 0
        motor = max(-self.speed_limit, min(self.speed_limit, motor))
        return Command(velocity_rpm=motor / RPM_TO_RAD_S), motor

    def _adapt(self, e2: float, phi: float, dalpha1: float, w: float, dt: float) -> None:
        p = self.params
        low, high = p.theta_bounds
        self.theta_f = adapt(
            self.theta_f, p.gamma_theta * e2 * phi, dt, p.leakage, 1.0, low, high, p.projection
        )
        self.load = adapt(
            self.load,
            p.gamma_load * e2,
            dt,
            p.leakage,
            self.friction.load_torque,
            -p.load_bound_nm,
            p.load_bound_nm,
            p.projection,
        )
        if p.gamma_j:
            self.j = adapt(
                self.j,
                p.gamma_j * e2 * dalpha1,
                dt,
                p.leakage,
                self.j0,
                0.2 * self.j0,
                4 * self.j0,
                p.projection,
            )
        if p.gamma_b:
            self.b = adapt(
                self.b,
                p.gamma_b * e2 * w,
                dt,
                p.leakage,
                self.friction.sigma2,
                0.0,
                10 * self.friction.sigma2 + 1e4,
                p.projection,
            )

    def internals(self) -> dict[str, float]:
        return self._last or {
            k: 0.0
            for k in ("ibac_theta_f", "ibac_load_nm", "ibac_z0_urad", "ibac_speed_est_deg_s", "ibac_e2_deg_s")
            + (("ibac_breakaway",) if self.breakaway else ())
        }


def feedforward_loop_gain(gear: GearSpec, friction: FrictionModel, command_filter_s: float) -> float:
    """The motor-speed feedback the LuGre feedforward closes through the estimated rudder speed (plant_emulator/MODEL.md §6.4
    rule 7): C_h·S/(D_m²·τ_f), S = (Ts − Tc)·√(2/e)/ωs the steepest Stribeck slope. The estimate carries the motor's
    speed (q_p·ωm/D_m) and C_h·dF̂/dt turns F̂'s change into flow: 0.6 on `realistic`, 13.5 on the `paper` twin."""
    slope = abs(friction.ts - friction.tc) * math.sqrt(2 / math.e) / friction.ws
    return gear.capacitance_m3_pa * slope / (gear.vane_displacement_m3_rad**2 * command_filter_s)


@dataclass(frozen=True)
class LugreFfParams(IbacParams):
    """``lugre_ff``: the same LuGre compensation with every adaptation off."""

    adapt: bool = False


class LugreFfController(IbacController):
    pass
