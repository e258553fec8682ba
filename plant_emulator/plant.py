"""The plant as an object: state, inputs and parameters around :func:`model.advance`.

Holds time in integration steps, so ``advance`` never accumulates rounding drift, and exposes the
outputs the emulated sensors publish. Fault injection changes inputs here (scales, load torque).
"""

from __future__ import annotations

import math

import numpy as np

from drivers.units import RAD_S_TO_RPM
from plant_emulator import model as m
from plant_emulator.params import Preset


class Plant:
    """One steering gear. All quantities SI unless the name says otherwise."""

    def __init__(self, preset: Preset) -> None:
        self.preset = preset
        self.params = preset.plant
        self.p = preset.plant.to_array()
        self.step_s = preset.step_s
        self.x = np.zeros(m.N_STATES)
        self.u = m.default_inputs()
        self.steps = 0
        self.reset()
        # Load (or compile) the integrator now, not at the first SYNC: that takes 0.3 s here and
        # seconds inside User-Mode Linux, and a node must not announce itself before it can answer.
        m.advance(self.x.copy(), self.u.copy(), self.p, self.step_s, 0)

    def reset(self) -> None:
        self.x[:] = 0.0
        self.x[m.X_P1] = self.x[m.X_P2] = self.params.p_boost
        self.x[m.X_TH] = math.radians(self.preset.initial_angle_deg)
        self.x[m.X_Z] = self._bristles_at_rest()
        self.u[:] = m.default_inputs()
        self.u[m.U_TLOAD] = self.preset.load_torque
        self.u[m.U_FSCALE] = self.preset.friction_scale
        self.steps = 0

    def _bristles_at_rest(self) -> float:
        """The bristle deflection that holds the load bias and the bench spring at the start, with both chambers at
        boost pressure: a gear that has stood under its load is at rest, it does not creep when the run begins (with
        z = 0 the paper twin crept 0.05° in its first 20 ms, before any command). Clipped to what the seals can hold."""
        friction = self.preset.friction_scale * self.params.sigma0
        if friction <= 0.0:
            return 0.0
        held = -(self.preset.load_torque + self.params.g_spring * self.x[m.X_TH])
        z_max = m.bristle_limit(self.p)
        return min(max(held / friction, -z_max), z_max)

    @property
    def time(self) -> float:
        return self.steps * self.step_s

    def advance(self, dt: float) -> None:
        """Integrate over ``dt`` (rounded to whole steps) with the inputs held."""
        n = round(dt / self.step_s)
        if n > 0:
            m.advance(self.x, self.u, self.p, self.step_s, n)
            self.steps += n

    def advance_to(self, t: float) -> None:
        self.advance(t - self.time)

    # ---- inputs --------------------------------------------------------------------------------
    def command_velocity(self, speed_rpm: float) -> None:
        self.u[m.U_MODE] = m.MODE_VELOCITY
        self.u[m.U_WREF] = speed_rpm / RAD_S_TO_RPM

    def command_torque(self, torque_nm: float) -> None:
        if self.u[m.U_MODE] != m.MODE_TORQUE:
            self.x[m.X_IPI] = 0.0
        self.u[m.U_MODE] = m.MODE_TORQUE
        self.u[m.U_TREF] = torque_nm

    def brake(self) -> None:
        """Power stage off, holding brake on."""
        self.u[m.U_MODE] = m.MODE_BRAKE
        self.x[m.X_IPI] = 0.0

    # ---- outputs -------------------------------------------------------------------------------
    @property
    def angle_deg(self) -> float:
        return math.degrees(self.x.item(m.X_TH))

    @property
    def rudder_speed_deg_s(self) -> float:
        return math.degrees(self.x.item(m.X_W))

    @property
    def motor_speed_rpm(self) -> float:
        return self.x.item(m.X_WM) * RAD_S_TO_RPM

    @property
    def motor_torque_nm(self) -> float:
        return self.x.item(m.X_TE)

    @property
    def p1_bar(self) -> float:
        return self.x.item(m.X_P1) / 1e5

    @property
    def p2_bar(self) -> float:
        return self.x.item(m.X_P2) / 1e5

    @property
    def electrical_power_w(self) -> float:
        return m.electrical_power(self.x, self.p)

    @property
    def mechanical_power_w(self) -> float:
        return float(self.x[m.X_TE] * self.x[m.X_WM])

    @property
    def energy_j(self) -> float:
        return float(self.x[m.X_EEL])

    @property
    def phase_current_a(self) -> float:
        return m.phase_current_rms(self.x, self.p)
