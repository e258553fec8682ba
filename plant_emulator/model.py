"""The steering-gear physics of plant_emulator/MODEL.md §1 as a pure function, compiled with numba.

``advance(x, u, p, h, n)`` integrates the state ``x`` in place over ``n`` fixed RK4 steps of ``h``
seconds with the inputs ``u`` held (zero-order hold per control period). RK4 at 50 µs is stable for
every mode of the default set (fastest non-exact mode ≈ 5000 1/s, h·λ = 0.25) and converged
(see tests/test_plant.py). numba runs it at ≈0.3 µs a step, two orders of magnitude faster than the
same code in CPython (set NUMBA_DISABLE_JIT=1 to run it uncompiled; results are identical).

Chain: drive speed PI (or torque set-point) → first-order torque lag → motor/pump shaft with
viscous and regularised Stribeck friction and a holding brake → pump flow with internal leakage →
two compressible chambers with cross-port relief and boost check valves → rotary vane with
inertia, damping, bench spring, end stops, LuGre friction and an external load torque.
"""

from __future__ import annotations

import math
from typing import Final

import numba
import numpy as np

# ---- parameter vector layout (PlantParams builds it by these names) ---------------------------
PARAM_NAMES: Final = (
    "j_t",
    "b_t",
    "tau_i",
    "kp_speed",
    "ki_speed",
    "torque_limit",
    "accel_limit",
    "brake_damping",
    "tc_m",
    "ts_m",
    "ws_m",
    "sigma2_m",
    "w_eps_m",
    "pole_pairs",
    "psi_f",
    "r_s",
    "p_idle",
    "d_p",
    "c_ip",
    "c_im",
    "c_em",
    "eta_hm",
    "beta_e",
    "air_fraction",
    "beta_liquid",
    "p_air_ref",
    "polytropic_n",
    "v0",
    "v_dead",
    "p_boost",
    "k_cv",
    "dp_cv",
    "p_relief",
    "k_rv",
    "p_vap",
    "d_m",
    "j_m",
    "b_m",
    "g_spring",
    "theta_stop",
    "k_stop",
    "c_stop",
    "tc",
    "ts_pos",
    "ts_neg",
    "ws",
    "sigma0",
    "sigma1",
    "sigma2",
    "wd",
)
(
    J_T,
    B_T,
    TAU_I,
    KP_S,
    KI_S,
    T_LIM,
    ACC_LIM,
    B_BRAKE,
    TC_M,
    TS_M,
    WS_M,
    S2_M,
    WEPS_M,
    POLES,
    PSI_F,
    R_S,
    P_IDLE,
    D_P,
    C_IP,
    C_IM,
    C_EM,
    ETA_HM,
    BETA_E,
    AIR_X0,
    BETA_L,
    P_AIR0,
    N_POLY,
    V0,
    V_DEAD,
    P_BOOST,
    K_CV,
    DP_CV,
    P_RELIEF,
    K_RV,
    P_VAP,
    D_M,
    J_M,
    B_M,
    G_SPR,
    TH_STOP,
    K_STOP,
    C_STOP,
    TC,
    TS_POS,
    TS_NEG,
    WS,
    SIGMA0,
    SIGMA1,
    SIGMA2,
    WD,
) = range(len(PARAM_NAMES))

# ---- state vector ------------------------------------------------------------------------------
STATE_NAMES: Final = (
    "motor_speed",
    "motor_torque",
    "speed_pi_integral",
    "p1",
    "p2",
    "angle",
    "rudder_speed",
    "bristle_z",
    "energy_el",
    "energy_mech",
    "energy_loss",
    "speed_ref_ramped",
)
(X_WM, X_TE, X_IPI, X_P1, X_P2, X_TH, X_W, X_Z, X_EEL, X_EIN, X_ELOSS, X_WR) = range(len(STATE_NAMES))
N_STATES: Final = len(STATE_NAMES)
N_DYN: Final = 11  # states integrated by RK4 (the ramp is discrete)

# ---- input vector ------------------------------------------------------------------------------
INPUT_NAMES: Final = (
    "mode",
    "speed_ref",
    "torque_ref",
    "torque_scale",
    "load_torque",
    "friction_scale",
    "leak_scale",
    "beta_scale",
)
(U_MODE, U_WREF, U_TREF, U_TSCALE, U_TLOAD, U_FSCALE, U_LSCALE, U_BSCALE) = range(len(INPUT_NAMES))
N_INPUTS: Final = len(INPUT_NAMES)
MODE_BRAKE: Final = 0.0  # power stage off, holding brake on
MODE_VELOCITY: Final = 1.0
MODE_TORQUE: Final = 2.0


def default_inputs() -> np.ndarray:
    u = np.zeros(N_INPUTS)
    u[U_TSCALE] = u[U_FSCALE] = u[U_LSCALE] = u[U_BSCALE] = 1.0
    return u


@numba.njit(cache=True, fastmath=False)
def _bulk_modulus(p_abs: float, p: np.ndarray) -> float:
    if p[AIR_X0] <= 0.0:
        return float(p[BETA_E])
    pa = max(p_abs, 1e4)
    x = p[AIR_X0] * (p[P_AIR0] / pa) ** (1.0 / p[N_POLY])
    return float(1.0 / (1.0 / p[BETA_L] + x / (p[N_POLY] * pa)))


@numba.njit(cache=True, fastmath=False)
def lugre(
    w: float,
    z: float,
    tc: float,
    ts: float,
    ws: float,
    sigma0: float,
    sigma1: float,
    sigma2: float,
    wd: float,
) -> tuple[float, float]:
    """LuGre friction (Canudas de Wit et al. 1995): returns (dz/dt, friction force or torque).

    dz/dt = w − σ0·|w|·z / Tss(w),  Tss = Tc + (Ts − Tc)·exp(−(w/ws)²),
    F = σ0·z + σ1(w)·dz/dt + σ2·w,  σ1(w) = σ1·exp(−(w/wd)²) when wd > 0 (taper), else σ1.
    """
    r = w / ws
    t_ss = tc + (ts - tc) * math.exp(-r * r)
    dz = w - sigma0 * abs(w) * z / t_ss
    s1 = sigma1
    if wd > 0.0:
        rd = w / wd
        s1 = sigma1 * math.exp(-rd * rd)
    return dz, sigma0 * z + s1 * dz + sigma2 * w


@numba.njit(cache=True, fastmath=False)
def derivatives(x: np.ndarray, u: np.ndarray, p: np.ndarray, dx: np.ndarray) -> None:
    """dx = f(x, u, p) for the first N_DYN states (the others are left alone)."""
    wm = x[X_WM]
    te = x[X_TE]
    p1 = x[X_P1]
    p2 = x[X_P2]
    th = x[X_TH]
    w = x[X_W]
    z = x[X_Z]
    mode = u[U_MODE]

    # --- drive: speed PI with conditional-integration anti-windup, or torque set-point ---------
    t_max = p[T_LIM] * u[U_TSCALE]
    d_ipi = 0.0
    brake = 0.0
    if mode == MODE_VELOCITY:
        err = x[X_WR] - wm
        t_star = p[KP_S] * err + x[X_IPI]
        if t_star > t_max:
            t_star = t_max
            if err < 0.0:
                d_ipi = p[KI_S] * err
        elif t_star < -t_max:
            t_star = -t_max
            if err > 0.0:
                d_ipi = p[KI_S] * err
        else:
            d_ipi = p[KI_S] * err
    elif mode == MODE_TORQUE:
        t_star = min(max(u[U_TREF], -t_max), t_max)
    else:
        t_star = 0.0
        brake = p[B_BRAKE] * wm
    d_te = (t_star - te) / p[TAU_I]

    # --- motor shaft ---------------------------------------------------------------------------
    q_p = p[D_P] / (2.0 * math.pi)
    p_l = p1 - p2
    pump_hyd = q_p * p_l  # ideal pump torque
    if pump_hyd * wm >= 0.0:
        t_pump = pump_hyd / p[ETA_HM]  # pumping: the motor pays the mechanical losses
    else:
        t_pump = pump_hyd * p[ETA_HM]  # back-driven: the losses brake it
    t_fm = 0.0
    if p[TC_M] > 0.0:
        r = wm / p[WS_M]
        t_fm = (p[TC_M] + (p[TS_M] - p[TC_M]) * math.exp(-r * r)) * math.tanh(wm / p[WEPS_M]) + p[S2_M] * wm
    d_wm = (te - t_pump - p[B_T] * wm - t_fm - brake) / p[J_T]

    # --- hydraulics ----------------------------------------------------------------------------
    leak = u[U_LSCALE]
    q_pump = q_p * wm - p[C_IP] * leak * p_l
    v1 = max(p[V0] + p[D_M] * th, p[V_DEAD])
    v2 = max(p[V0] - p[D_M] * th, p[V_DEAD])
    q_rv = 0.0
    if p_l > p[P_RELIEF]:
        q_rv = p[K_RV] * (p_l - p[P_RELIEF])
    elif p_l < -p[P_RELIEF]:
        q_rv = p[K_RV] * (p_l + p[P_RELIEF])
    q_cv1 = p[K_CV] * max(p[P_BOOST] - p1 - p[DP_CV], 0.0)
    q_cv2 = p[K_CV] * max(p[P_BOOST] - p2 - p[DP_CV], 0.0)
    q_im = p[C_IM] * leak * p_l
    q_em1 = p[C_EM] * leak * p1
    q_em2 = p[C_EM] * leak * p2
    beta1 = _bulk_modulus(p1, p) * u[U_BSCALE]
    beta2 = _bulk_modulus(p2, p) * u[U_BSCALE]
    d_p1 = beta1 / v1 * (q_pump - p[D_M] * w - q_im - q_em1 - q_rv + q_cv1)
    d_p2 = beta2 / v2 * (-q_pump + p[D_M] * w + q_im - q_em2 + q_rv + q_cv2)
    if p1 <= p[P_VAP] and d_p1 < 0.0:
        d_p1 = 0.0
    if p2 <= p[P_VAP] and d_p2 < 0.0:
        d_p2 = 0.0

    # --- LuGre rudder friction -----------------------------------------------------------------
    ts = p[TS_POS] if w >= 0.0 else p[TS_NEG]
    dz, t_lugre = lugre(w, z, p[TC], ts, p[WS], p[SIGMA0], p[SIGMA1], p[SIGMA2], p[WD])
    f_scale = u[U_FSCALE]
    t_fr = f_scale * t_lugre

    # --- end stops -----------------------------------------------------------------------------
    t_stop = 0.0
    stop_loss = 0.0
    over = abs(th) - p[TH_STOP]
    if over > 0.0:
        t_stop = p[K_STOP] * over * math.copysign(1.0, th) + p[C_STOP] * w
        stop_loss = p[C_STOP] * w * w

    t_load = u[U_TLOAD]
    d_w = (p[D_M] * p_l - p[B_M] * w - p[G_SPR] * th - t_fr - t_load - t_stop) / p[J_M]

    # --- energy book-keeping (diagnostics and the power meter) ---------------------------------
    i_q = te / (1.5 * p[POLES] * p[PSI_F])
    p_el = te * wm + 1.5 * p[R_S] * i_q * i_q + p[P_IDLE]
    beta_ref = p[BETA_E] * u[U_BSCALE]
    loss = (
        p[B_T] * wm * wm
        + t_fm * wm
        + brake * wm
        + (t_pump - pump_hyd) * wm
        + (p[C_IP] * leak + p[C_IM] * leak) * p_l * p_l
        + p[C_EM] * leak * (p1 * p1 + p2 * p2)
        + q_rv * p_l
        - p1 * q_cv1
        - p2 * q_cv2
        - p[D_M] * w * (p1 * p1 - p2 * p2) / (2.0 * beta_ref)
        + p[B_M] * w * w
        + t_fr * w
        - f_scale * p[SIGMA0] * z * dz
        + stop_loss
        + t_load * w
    )

    dx[X_WM] = d_wm
    dx[X_TE] = d_te
    dx[X_IPI] = d_ipi
    dx[X_P1] = d_p1
    dx[X_P2] = d_p2
    dx[X_TH] = w
    dx[X_W] = d_w
    dx[X_Z] = dz
    dx[X_EEL] = p_el
    dx[X_EIN] = te * wm
    dx[X_ELOSS] = loss


@numba.njit(cache=True, fastmath=False)
def bristle_limit(p: np.ndarray) -> float:
    """The largest bristle deflection |z| (the breakaway of the stronger direction over σ0): the integrator's guard
    and the most a gear starting at rest can hold its load with."""
    return float(max(p[TS_POS], p[TS_NEG]) / p[SIGMA0])


@numba.njit(cache=True, fastmath=False)
def advance(x: np.ndarray, u: np.ndarray, p: np.ndarray, h: float, n: int) -> None:
    """Integrate ``x`` in place over ``n`` RK4 steps of ``h`` with ``u`` held."""
    k1 = np.empty(N_DYN)
    k2 = np.empty(N_DYN)
    k3 = np.empty(N_DYN)
    k4 = np.empty(N_DYN)
    xs = x.copy()
    z_max = bristle_limit(p)
    for _ in range(n):
        # speed-reference slew limit of the drive ("soft start"), applied per step
        if u[U_MODE] == MODE_VELOCITY and p[ACC_LIM] > 0.0:
            dw = u[U_WREF] - x[X_WR]
            lim = p[ACC_LIM] * h
            x[X_WR] += min(max(dw, -lim), lim)
        else:
            x[X_WR] = u[U_WREF] if u[U_MODE] == MODE_VELOCITY else x[X_WM]
        derivatives(x, u, p, k1)
        for i in range(N_DYN):
            xs[i] = x[i] + 0.5 * h * k1[i]
        xs[X_WR] = x[X_WR]
        derivatives(xs, u, p, k2)
        for i in range(N_DYN):
            xs[i] = x[i] + 0.5 * h * k2[i]
        derivatives(xs, u, p, k3)
        for i in range(N_DYN):
            xs[i] = x[i] + h * k3[i]
        derivatives(xs, u, p, k4)
        for i in range(N_DYN):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        # guards: bristle deflection bound, cavitation floor, integrator bound
        if x[X_Z] > z_max:
            x[X_Z] = z_max
        elif x[X_Z] < -z_max:
            x[X_Z] = -z_max
        x[X_P1] = max(x[X_P1], p[P_VAP])
        x[X_P2] = max(x[X_P2], p[P_VAP])
        t_max = p[T_LIM] * u[U_TSCALE]
        if x[X_IPI] > t_max:
            x[X_IPI] = t_max
        elif x[X_IPI] < -t_max:
            x[X_IPI] = -t_max


def electrical_power(x: np.ndarray, p: np.ndarray) -> float:
    """DC-link power: mechanical power plus copper losses plus the drive's idle draw (W).

    In Python floats (``item``): the same IEEE operations as on numpy scalars, at half their cost.
    """
    te: float = x.item(X_TE)
    i_q = te / (1.5 * p.item(POLES) * p.item(PSI_F))
    power: float = te * x.item(X_WM) + 1.5 * p.item(R_S) * i_q * i_q + p.item(P_IDLE)
    return power


def phase_current_rms(x: np.ndarray, p: np.ndarray) -> float:
    current: float = abs(x.item(X_TE)) / (1.5 * p.item(POLES) * p.item(PSI_F)) / math.sqrt(2.0)
    return current


def stored_energy(x: np.ndarray, p: np.ndarray, u: np.ndarray) -> float:
    """Kinetic, oil-elastic, bristle, spring and stop energy (J), for the energy-balance check."""
    beta = p[BETA_E] * u[U_BSCALE]
    v1 = max(p[V0] + p[D_M] * x[X_TH], p[V_DEAD])
    v2 = max(p[V0] - p[D_M] * x[X_TH], p[V_DEAD])
    over = max(abs(x[X_TH]) - p[TH_STOP], 0.0)
    return float(
        0.5 * p[J_T] * x[X_WM] ** 2
        + 0.5 * p[J_M] * x[X_W] ** 2
        + v1 * x[X_P1] ** 2 / (2 * beta)
        + v2 * x[X_P2] ** 2 / (2 * beta)
        + 0.5 * u[U_FSCALE] * p[SIGMA0] * x[X_Z] ** 2
        + 0.5 * p[G_SPR] * x[X_TH] ** 2
        + 0.5 * p[K_STOP] * over**2
    )
