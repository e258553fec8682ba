"""The model-based controllers: each practical rule of plant_emulator/MODEL.md §6.4 has a test that fails without it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.campaign.runner import run_campaign
from bench.config import CampaignConfig, CampaignTest, ControllerSpec, ReferenceSpec, load_station
from bench.controllers.base import Setpoint
from bench.controllers.common import FrictionModel, LugreObserver, TrackingFilter, adapt
from bench.results.recorder import read_signals

TRUE_REALISTIC = {"tc": 1000.0, "ts": 1500.0, "ws": 0.02, "sigma0": 1.5e7, "sigma1": 2.74e4, "sigma2": 2500.0}
STEP = CampaignTest("step", ReferenceSpec(type="step", amplitude_deg=5.0, at_s=0.2), 1.0)
SINE = CampaignTest("sine", ReferenceSpec(type="sine", amplitude_deg=5.0, frequency_hz=0.2), 5.0)


def closed_loop(
    tmp_path: Path, test: CampaignTest, controller_type: str, preset: str = "realistic", **params: Any
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if controller_type in ("ibac", "lugre_ff"):
        params.setdefault("friction", TRUE_REALISTIC)
    spec = ControllerSpec("c", controller_type, params)
    out = tmp_path / f"{controller_type}-{len(list(tmp_path.iterdir()))}"
    summary = run_campaign(
        CampaignConfig(name="t", tests=(test,), controllers=(spec,), presets=(preset,)),
        load_station(None),
        out,
    )
    run = summary["runs"][0]
    signals = read_signals(out / run["dir"] / "signals.csv")
    test_rows = signals["phase"] == 2
    return run, {k: v[test_rows] for k, v in signals.items()}


def total_variation(x: np.ndarray) -> float:
    return float(np.sum(np.abs(np.diff(x))))


@pytest.mark.parametrize(
    "controller",
    [
        "ibac",  # make test: one of three
        pytest.param("lugre_ff", marks=pytest.mark.heavy),
        pytest.param("adrc", marks=pytest.mark.heavy),
    ],
)
def test_controllers_track_a_sine_far_better_than_pid(tmp_path: Path, controller: str) -> None:
    pid, _ = closed_loop(tmp_path, SINE, "pid")
    run, _ = closed_loop(tmp_path, SINE, controller)
    assert run["outcome"] == "completed"
    assert run["metrics"]["iae_deg_s"] < 0.1 * pid["metrics"]["iae_deg_s"]
    assert run["metrics"]["stick_slip_s"] < 0.1 * pid["metrics"]["stick_slip_s"]


def test_torque_form_tracks_too(tmp_path: Path) -> None:
    run, signals = closed_loop(tmp_path, SINE, "ibac", form="torque")
    assert run["outcome"] == "completed" and run["metrics"]["max_error_deg"] < 0.5
    assert np.any(signals["cmd_torque_nm"] != 0) and np.all(signals["cmd_speed_rpm"] == 0)


def test_rule1_exact_observer_update_is_stable_where_euler_is_not() -> None:
    friction = FrictionModel(**TRUE_REALISTIC)
    w = 0.2  # sliding: a = σ0·|ω|/Tc = 3000 1/s, a·T_s = 3 at 1 kHz
    exact, euler = (
        LugreObserver(friction, 0.0, 0.0, exact=True),
        LugreObserver(friction, 0.0, 0.0, exact=False),
    )
    for _ in range(50):
        exact.update(w, 0.0, 1e-3)
        euler.update(w, 0.0, 1e-3)
    z_steady = friction.steady(w) / friction.sigma0
    assert exact.z0 == pytest.approx(z_steady, rel=1e-9)
    assert abs(euler.z0) > 1e3 * z_steady, "explicit Euler diverges at a·T_s = 3"


def p99_step(x: np.ndarray) -> float:
    return float(np.percentile(np.abs(np.diff(x)), 99))


def test_rule2_sigma1_feedforward_chatters(tmp_path: Path) -> None:
    default_run, default = closed_loop(tmp_path, SINE, "ibac")
    sigma1_run, with_sigma1 = closed_loop(tmp_path, SINE, "ibac", sigma1_feedforward=True)
    # measured: ×1.9 total variation, ×2.0 period-to-period steps, +20 % peak power
    assert total_variation(with_sigma1["cmd_speed_rpm"]) > 1.5 * total_variation(default["cmd_speed_rpm"])
    assert p99_step(with_sigma1["cmd_speed_rpm"]) > 1.5 * p99_step(default["cmd_speed_rpm"])
    assert sigma1_run["metrics"]["peak_power_w"] > default_run["metrics"]["peak_power_w"]


def test_rule3_projection_and_leakage_keep_the_adaptation_bounded() -> None:
    value_free, value_safe = 1.0, 1.0
    for _ in range(
        200_000
    ):  # 200 s of a persistent bias in the adaptation signal (an unmodelled load, noise)
        value_free = adapt(value_free, 0.05, 1e-3, 0.0, 1.0, 0.2, 3.0, project=False)
        value_safe = adapt(value_safe, 0.05, 1e-3, 0.15, 1.0, 0.2, 3.0, project=True)
    assert value_free > 10.0
    assert value_safe == pytest.approx(1.0 + 0.05 / 0.15, rel=1e-3)


def test_rule3_in_closed_loop_the_friction_scale_stays_in_its_bounds(tmp_path: Path) -> None:
    wrong = dict(TRUE_REALISTIC, tc=500.0, ts=750.0)  # a deliberately wrong (halved) friction file
    run, signals = closed_loop(tmp_path, SINE, "ibac", friction=wrong, gamma_theta=0.05)
    theta = signals["ibac_theta_f"]
    assert theta.min() >= 0.2 and theta.max() <= 3.0
    assert theta[-1] > 1.3, "adaptation moved the friction scale toward the truth (×2)"
    assert run["outcome"] == "completed"


def test_rule4_the_tracking_prefilter_tames_a_step(tmp_path: Path) -> None:
    filtered, _ = closed_loop(tmp_path, STEP, "ibac")
    raw, _ = closed_loop(tmp_path, STEP, "ibac", prefilter_rad_s=0.0)
    assert raw["metrics"]["peak_power_w"] > 2 * filtered["metrics"]["peak_power_w"]
    assert raw["metrics"]["overshoot_pct"] > filtered["metrics"]["overshoot_pct"]


def test_tracking_filter_passes_smooth_references_and_limits_steps() -> None:
    f = TrackingFilter(80.0, 0.18, 5.0)
    w = 2 * math.pi * 0.2
    for k in range(3000):
        t = k * 1e-3
        out = f.update(
            Setpoint(5 * math.sin(w * t) + 1.0, 5 * w * math.cos(w * t), -5 * w * w * math.sin(w * t)), 1e-3
        )
    assert math.degrees(out[0]) == pytest.approx(5 * math.sin(w * 2.999) + 1.0, abs=4e-3), (
        "no lag beyond the half period of holding r(t)"
    )
    lagging = TrackingFilter(80.0, 0.18, 5.0)
    for k in range(3000):  # the same reference without its derivatives: a plain prefilter lags it
        t = k * 1e-3
        late = lagging.update(Setpoint(5 * math.sin(w * t) + 1.0), 1e-3)
    assert abs(math.degrees(late[0]) - (5 * math.sin(w * 2.999) + 1.0)) > 0.1
    step = TrackingFilter(80.0, 0.18, 5.0)
    rates, accels = [], []
    for _ in range(1000):
        _, rate, accel = step.update(Setpoint(5.0), 1e-3)
        rates.append(rate)
        accels.append(accel)
    assert max(rates) <= 0.18 + 1e-12 and max(np.abs(accels)) <= 5.0 + 1e-12


def test_rule5_the_command_filter_keeps_the_speed_command_smooth(tmp_path: Path) -> None:
    filtered_run, filtered = closed_loop(tmp_path, SINE, "ibac")
    # the feedforward stays on the estimate, as with the filter (auto would move it to the reference: without the
    # filter its loop gain through the estimate, rule 7, is 10× larger, 6.0)
    raw_run, raw = closed_loop(tmp_path, SINE, "ibac", command_filter_s=0.0, feedforward_speed="estimate")
    # measured: ×3.5 period-to-period steps of the speed command, ×2.5 peak power
    assert p99_step(raw["cmd_speed_rpm"]) > 2.5 * p99_step(filtered["cmd_speed_rpm"])
    assert raw_run["metrics"]["peak_power_w"] > 1.8 * filtered_run["metrics"]["peak_power_w"]


def test_lugre_ff_does_not_adapt(tmp_path: Path) -> None:
    _, signals = closed_loop(tmp_path, SINE, "lugre_ff")
    assert np.all(signals["ibac_theta_f"] == 1.0)


@pytest.mark.parametrize(
    "preset",
    [
        "robustness/friction-x2.yaml",  # make test: one of two
        pytest.param("robustness/load-plus3k.yaml", marks=pytest.mark.heavy),
    ],
)
def test_ibac_and_adrc_stay_bounded_on_off_nominal_gears(tmp_path: Path, preset: str) -> None:
    from bench.config import CAMPAIGNS_DIR

    for controller, params in (
        ("ibac", {"friction": str(CAMPAIGNS_DIR / "friction/identified-realistic.yaml")}),
        ("adrc", {}),
    ):
        run, signals = closed_loop(tmp_path, SINE, controller, preset=str(CAMPAIGNS_DIR / preset), **params)
        assert run["outcome"] == "completed", run
        assert run["metrics"]["max_error_deg"] < 1.0
        assert np.all(np.isfinite(signals["cmd_speed_rpm"]))


def test_the_torque_form_keeps_the_motor_within_the_speed_limit_on_the_soft_paper_gear(
    tmp_path: Path,
) -> None:
    """In CST mode nothing else bounds the motor speed: on the fitted paper gear's −5° step the torque form ran the
    motor to 8000 rpm, the low side cavitated and the plausibility check tripped. The governor keeps it near 3000 rpm,
    braking where the chamber pressure back-drives the pump (3715 rpm at zero torque without)."""
    neg = CampaignTest("step_neg", ReferenceSpec(type="step", amplitude_deg=-5.0, at_s=0.2), 1.5)
    friction = "../bench/campaigns/friction/identified-paper.yaml"
    run, signals = closed_loop(
        tmp_path, neg, "ibac", preset="paper", form="torque", friction=str(Path(__file__).parent / friction)
    )
    assert run["outcome"] == "completed", run.get("trip")
    # at full torque the motor gains 284 rpm in one 1 ms period, and the governor sees the speed once a period:
    # measured 3226 rpm (3311 on the previous fit; 3715 without the brake, 8000 without the governor)
    assert np.max(np.abs(signals["motor_speed_rpm"])) < 3000.0 * 1.15
    # no cavitation; it arrives (measured 0.22° past: with k2 below the oil mode, rule 9, it overshoots 4.4 % and
    # the seals hold it there; 0.2° before)
    assert np.min(signals["p1_bar"]) > 0.0 and abs(signals["angle_deg"][-1] + 5.0) < 0.25


@pytest.mark.parametrize("controller", ["ibac", "lugre_ff"])
def test_a_compensator_leaves_a_gear_at_rest_under_its_load_bias_alone(
    tmp_path: Path, controller: str
) -> None:
    """The observer starts with the seals holding the friction file's load bias (σ0·ẑ = −T_L): started at ẑ = 0 it
    asked the pump for the whole −2.8 kN·m before the step (14 bar, the rudder pushed 0.01° back) and the +step
    began with a reversal. Until the step at 0.2 s the rudder and the chamber pressures stay where they were."""
    friction = str(Path(__file__).parent / "../bench/campaigns/friction/identified-paper.yaml")
    run, signals = closed_loop(tmp_path, STEP, controller, preset="paper", friction=friction)
    assert run["outcome"] == "completed"
    before = signals["test_t_s"] < 0.2
    assert np.all(signals["angle_deg"][before] == 0.0)
    assert np.max(np.abs(signals["p1_bar"][before] - signals["p2_bar"][before])) < 1.0
    assert run["metrics"]["dead_zone_s"] < 0.07  # measured 54 ms, the PID's (129 and 300 ms before)


PAPER_FRICTION = str(Path(__file__).parent / "../bench/campaigns/friction/identified-paper.yaml")
SHORT_SINE = CampaignTest("sine", ReferenceSpec(type="sine", amplitude_deg=5.0, frequency_hz=0.2), 2.5)


@pytest.mark.slow
def test_rule7_on_the_soft_paper_gear_the_friction_model_runs_on_the_reference_speed(tmp_path: Path) -> None:
    """On the soft gear the continuity estimate of the rudder speed carries the motor's speed above the 12 Hz
    hydraulic mode (the oil absorbs it, the rudder does not move), and C_h·dF̂/dt turns every change of F̂ into a
    motor-speed burst: with the observers on the estimate the pump drive limit-cycles at ≈95 Hz, ±3000 rpm (the
    whole sine: 4.7 kW of chatter, measured). On the reference's speed the same sine's first half period is calm."""
    smooth, _ = closed_loop(tmp_path, SHORT_SINE, "ibac", preset="paper", friction=PAPER_FRICTION)
    chatter, _ = closed_loop(
        tmp_path, SHORT_SINE, "ibac", preset="paper", friction=PAPER_FRICTION, feedforward_speed="estimate"
    )
    assert chatter["metrics"]["power_chatter_w"] > 4 * smooth["metrics"]["power_chatter_w"]
    assert chatter["metrics"]["chatter_freq_hz"] > 25.0  # well above the 12 Hz oil mode (measured 39 Hz here)
    assert smooth["metrics"]["iae_deg_s"] < chatter["metrics"]["iae_deg_s"]


def test_rule9_the_torque_forms_gain_stays_below_the_hydraulic_mode() -> None:
    """k2 = J_eq·min(50, ω_h/5): unchanged on realistic (ω_h 296 rad/s), 15 1/s on the paper gear (ω_h 76 rad/s)."""
    from bench.config import GearSpec
    from bench.controllers import ControllerContext, make

    for gear, per_s in ((GearSpec(), 50.0), (GearSpec(oil_volume_m3=6e-3, bulk_modulus_pa=6.96e7), 15.23)):
        context = ControllerContext(gear, 1e-3, 3000.0, 47.6)
        controller = make(
            ControllerSpec("c", "ibac", {"form": "torque", "friction": TRUE_REALISTIC}), context
        )
        assert controller.k2 / controller.j_eq == pytest.approx(per_s, rel=1e-3)  # type: ignore[attr-defined]


def test_rule8_no_adaptation_while_the_command_is_saturated() -> None:
    """A rudder stuck under a 5° error saturates the pump; what the command could not deliver is no evidence about
    friction or load. Adapting on it drove θ̂_f to its bound 3.0 during the paper gear's 234 ms −step dead zone, the
    rudder then ran 1.3° past the target (25 % overshoot, measured; 9.7 % with the freeze)."""
    from bench.config import GearSpec
    from bench.controllers import ControllerContext, Measurement, make

    context = ControllerContext(GearSpec(), 1e-3, 3000.0, 47.6)
    controller = make(
        ControllerSpec("c", "ibac", {"friction": TRUE_REALISTIC, "prefilter_rad_s": 0.0}), context
    )
    controller.reset()
    for k in range(300):  # a step's reference, the rudder at rest (stuck), 0.3 s
        command = controller.update(
            1e-3, Setpoint(5.0, 0.0), Measurement(k * 1e-3, 0.0, 0.0, 0.0, 5.0, 5.0, 0.0)
        )
        assert abs(command.velocity_rpm) == pytest.approx(3000.0)
    assert controller.internals()["ibac_theta_f"] == 1.0 and controller.internals()["ibac_load_nm"] == 0.0


def test_rule10_the_adrc_observer_stays_below_the_hydraulic_mode() -> None:
    """ω_o = min(ω_o, ω_h/4): 40 1/s on realistic (ω_h 296 rad/s, cap 74), 19 1/s on the paper gear (ω_h 76); ω_c
    moves with it, 10 → 4.76 1/s on the paper gear, the observer 4× above the loop as the defaults ask."""
    from bench.config import GearSpec
    from bench.controllers import ControllerContext, make

    for gear, omega_o, omega_c in (
        (GearSpec(), 40.0, 10.0),
        (GearSpec(oil_volume_m3=6e-3, bulk_modulus_pa=6.96e7), 19.04, 4.76),
    ):
        controller = make(ControllerSpec("c", "adrc", {}), ControllerContext(gear, 1e-3, 3000.0, 47.6))
        assert controller.omega_o == pytest.approx(omega_o, rel=1e-3)  # type: ignore[attr-defined]
        assert controller.omega_c == pytest.approx(omega_c, rel=1e-3)  # type: ignore[attr-defined]


def test_rule7_auto_keeps_the_estimate_on_the_stiff_gear_and_the_reference_on_the_soft_one() -> None:
    from bench.config import GearSpec
    from bench.controllers import ControllerContext, make
    from bench.controllers.common import load_friction
    from bench.controllers.ibac import feedforward_loop_gain

    campaigns = Path(__file__).parent / "../bench/campaigns"
    for preset, gear, gain in (
        ("realistic", GearSpec(), 0.599),
        ("paper", GearSpec(oil_volume_m3=6e-3, bulk_modulus_pa=6.96e7), 13.51),
    ):
        friction = load_friction("friction/identified-{preset}.yaml", campaigns, preset)
        assert feedforward_loop_gain(gear, friction, 0.01) == pytest.approx(gain, rel=1e-3)
        context = ControllerContext(gear, 1e-3, 3000.0, 47.6, preset, campaigns)
        controller = make(
            ControllerSpec("c", "ibac", {"friction": "friction/identified-{preset}.yaml"}), context
        )
        assert controller.on_reference is (gain >= 1.0)  # type: ignore[attr-defined]


def test_rule11_the_command_filter_is_no_faster_than_the_oil() -> None:
    """τ_f = max(τ_f, 1/ω_h): the 10 ms default on realistic (1/ω_h 3.4 ms), 13.1 ms on the paper gear; 0 stays 0."""
    from bench.config import GearSpec
    from bench.controllers import ControllerContext, make

    soft = GearSpec(oil_volume_m3=6e-3, bulk_modulus_pa=6.96e7)
    for gear, given, used in ((GearSpec(), 0.01, 0.01), (soft, 0.01, 0.01313), (soft, 0.0, 0.0)):
        spec = ControllerSpec("c", "ibac", {"friction": TRUE_REALISTIC, "command_filter_s": given})
        controller = make(spec, ControllerContext(gear, 1e-3, 3000.0, 47.6))
        assert controller.command_filter_s == pytest.approx(used, rel=1e-3)  # type: ignore[attr-defined]


def test_rule13_the_smooth_sign_is_continuous_through_rest_and_the_hard_sign_when_moving() -> None:
    """Tss(θ̇_d)·tanh(θ̇_d/ω_ε): no jump at θ̇_d = 0 (the hard sign jumps by 2·Ts, 12 kN·m on the paper twin), the
    load fed forward only while moving, within 0.1 % of Tss·sign beyond four widths; ω_ε = 0 is the bristle observer's
    σ0·ẑ0 and T̂_L exactly, and the torque form's gain stays ω_h/5 (rule 9)."""
    from bench.config import GearSpec
    from bench.controllers import ControllerContext, Measurement, make

    context = ControllerContext(GearSpec(oil_volume_m3=6e-3, bulk_modulus_pa=6.96e7), 1e-3, 3000.0, 47.6)
    width = 0.017
    smooth, hard = (
        make(ControllerSpec("c", "lugre_ff", {"friction": PAPER_FRICTION, "sign_width_rad_s": w}), context)
        for w in (width, 0.0)
    )
    fr = smooth.friction  # type: ignore[attr-defined]
    speeds = np.arange(-2400, 2401) * (width / 400)  # six widths either side, 0 among them
    ff = np.array([smooth.friction_feedforward(v) for v in speeds])  # type: ignore[attr-defined]
    assert np.max(np.abs(np.diff(ff[:, 0]))) < 1.01 * fr.ts / 400, "no steeper than Ts/ω_ε anywhere"
    assert tuple(ff[2400]) == (0.0, 0.0), "at rest: no friction, and the seals hold the load"
    moving = np.abs(speeds) >= 4 * width
    hard_sign = np.array([fr.steady(v) * math.copysign(1.0, v) for v in speeds[moving]])
    assert np.all(np.abs(ff[moving, 0] - hard_sign) < 1e-3 * np.abs(hard_sign))
    assert np.all(np.abs(ff[moving, 1] - fr.load_torque) < 1e-3 * abs(fr.load_torque))
    for k in range(
        400
    ):  # the bristle observer moved off its rest state: the same term, bit for bit, at any speed
        hard.update(1e-3, Setpoint(0.01 * k, 10.0), Measurement(k * 1e-3, 0.0, 0.0, 0.0, 5.0, 5.0, 0.0))
    assert hard.observer.z0 != 0.0  # type: ignore[attr-defined]
    for v in (-0.1, 0.0, 0.003, 0.2):
        assert hard.friction_feedforward(v) == (  # type: ignore[attr-defined]
            fr.sigma0 * hard.observer.z0,  # type: ignore[attr-defined]
            hard.load,  # type: ignore[attr-defined]
        )
    torque = {
        w: make(
            ControllerSpec(
                "c", "ibac", {"form": "torque", "friction": PAPER_FRICTION, "sign_width_rad_s": w}
            ),
            context,
        )
        for w in (width, 0.0)
    }
    assert torque[0.0].k2 / torque[0.0].j_eq == pytest.approx(15.23, rel=1e-3)  # type: ignore[attr-defined]
    assert torque[width].k2 / torque[width].j_eq == pytest.approx(6.35, rel=1e-3)  # type: ignore[attr-defined]


def test_rule14_the_breakaway_feedforward_engages_only_while_stuck_and_behind_and_releases_when_sliding() -> (
    None
):
    """The stiction feedforward of lugre_ff on the soft gear: nothing while the reference rests or is less than one
    oil-spring throw ahead of a stuck rudder; Ts in the reference's direction once it is; back to Tc·tanh once the
    rudder slides; and the weight moves by at most dt/τ_b a period, so it cannot follow ω̂ within one (rule 7)."""
    from bench.config import GearSpec
    from bench.controllers import ControllerContext, Measurement, make

    soft = ControllerContext(GearSpec(oil_volume_m3=6e-3, bulk_modulus_pa=6.96e7), 1e-3, 3000.0, 47.6)
    params = {"friction": PAPER_FRICTION, "sign_width_rad_s": 0.017, "breakaway_speed_rad_s": 0.05}
    c: Any = make(ControllerSpec("c", "lugre_ff", params), soft)
    fr, dt = c.friction, 1e-3
    assert c.breakaway and math.degrees(c.throw) == pytest.approx(0.6164, rel=1e-3)  # (Ts − Tc)·C_h/D_m²
    assert "ibac_breakaway" in c.internals()
    weights: list[float] = []

    def period(
        k: int, ref_deg: float, rate_deg_s: float, motor_rpm: float = 0.0, p1_bar: float = 50.0
    ) -> None:
        c.update(
            dt, Setpoint(ref_deg, rate_deg_s), Measurement(k * dt, 0.0, motor_rpm, 0.0, p1_bar, 50.0, 0.0)
        )
        weights.append(c.breakaway_weight)

    for k in range(200):  # at rest, the reference too: stuck, nothing demanded
        period(k, 0.0, 0.0)
    assert c.stuck and weights[-1] == 0.0
    rate = 6.0  # °/s, the sine's speed at its zero crossing: the rudder stays stuck at 0°
    engaged_at: int | None = None
    for k in range(200, 700):
        period(k, rate * (k - 199) * dt, rate)
        if engaged_at is None and weights[-1] > 0.0:
            engaged_at = k
    assert engaged_at is not None
    assert 0.1 < (engaged_at - 200) * dt < 0.13, (
        "engaged once the reference is a throw (0.62° at 6 °/s) ahead"
    )
    assert weights[-1] > 0.98
    assert c.friction_feedforward(math.radians(rate))[0] == pytest.approx(fr.ts, rel=0.03)
    for k in range(700, 940):  # thrown: the oil releases 0.2 bar a period at full pump speed, ω̂ ≈ 0.37 rad/s
        period(k, rate * (k - 199) * dt, rate, motor_rpm=3000.0, p1_bar=50.0 - 0.2 * (k - 699))
    assert not c.stuck
    for k in range(
        940, 1200
    ):  # sliding on at full pump speed, ω̂ ≈ 0.2 rad/s: between ω_b and 5·ω_b, not stuck
        period(k, rate * (k - 199) * dt, rate, motor_rpm=3000.0, p1_bar=2.0)
    assert not c.stuck and weights[-1] < 0.01
    assert c.friction_feedforward(math.radians(rate))[0] == pytest.approx(fr.tc, abs=0.01 * (fr.ts - fr.tc))
    assert np.max(np.abs(np.diff(weights))) <= dt / c.params.breakaway_s + 1e-12
    stiff = ControllerContext(
        GearSpec(), 1e-3, 3000.0, 47.6
    )  # realistic: the feedforward stays on ω̂ (rule 7)
    for context, given in ((stiff, params), (soft, {**params, "sign_width_rad_s": 0.0})):
        other: Any = make(ControllerSpec("c", "lugre_ff", given), context)
        assert not other.breakaway and "ibac_breakaway" not in other.internals()


@pytest.mark.heavy
def test_rule14_lugre_ff_on_the_soft_paper_gear_starts_and_reverses_with_the_breakaway_feedforward(
    tmp_path: Path,
) -> None:
    """Measured on the paper twin with the identified friction file: without it the sine starts 262 ms late and is
    2.39° off (the sliding map under the breakaway), the +step overshoots 17.9 % (the Stribeck rise fed while the
    rudder slides); with it 0.79° and 7.0 %, and less chatter on both."""
    runs = {
        (test.name, width): closed_loop(
            tmp_path,
            test,
            "lugre_ff",
            preset="paper",
            friction=PAPER_FRICTION,
            sign_width_rad_s=0.017,
            breakaway_speed_rad_s=width,
        )[0]["metrics"]
        for test in (SHORT_SINE, STEP)
        for width in (0.0, 0.05)
    }
    before, after = runs[("sine", 0.0)], runs[("sine", 0.05)]
    assert before["max_error_deg"] > 2.0 and after["max_error_deg"] < 1.0
    assert after["power_chatter_w"] < min(500.0, before["power_chatter_w"])
    before, after = runs[("step", 0.0)], runs[("step", 0.05)]
    assert before["overshoot_pct"] > 15.0 and after["overshoot_pct"] < 10.0
    assert after["power_chatter_w"] < before["power_chatter_w"]
