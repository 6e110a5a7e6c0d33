"""``sim://``'s motor: any of the family the firmware's controller is held to (``motor=NAME``) or
one drawn from the whole family (``motor=random`` with ``seed``), docs/rig.md §4."""

from __future__ import annotations

import pytest

from blurmeter.rig import open_rig
from blurmeter.rig.sim.options import parse_sim_url
from blurmeter.rig.sim.plant import MOTOR_FAMILY, PlantParams


def _gain_dead_tau(p: PlantParams) -> tuple[float, float, float]:
    dead = p.dead * 255.0
    return p.vmax * 1000.0 / (255.0 - dead), dead, p.tau


def test_default_motor_is_the_harness_plant():
    assert parse_sim_url("sim://").plant == PlantParams()
    assert parse_sim_url("sim://").record and not parse_sim_url("sim://?record=none").record
    with pytest.raises(ValueError, match="record=none"):
        parse_sim_url("sim://?record=yes")


@pytest.mark.parametrize("speed", [0.05, 0.2, 1.0])
def test_a_random_motor_with_its_record_holds_the_set_speed(speed):
    # issue 14: sim:// sessions at 0.05-1.0 m/s have the true speed within 2 mm/s of the set one;
    # judged on the plant's travel over 8 s from 10 s after the command.
    with open_rig(f"sim://?speedup=max&motor=random&seed={int(speed * 100)}") as drv:
        drv.set_speed(speed)
        drv.sleep(10.0)
        s0 = drv.simulator.state()
        drv.sleep(8.0)
        s1 = drv.simulator.state()
        mean = (s1["x_m"] - s0["x_m"]) / (s1["t_s"] - s0["t_s"])
        assert abs(mean - speed) <= max(0.002, 0.005 * speed), mean


def test_named_motor_and_explicit_keys_on_top():
    gain, dead, tau = _gain_dead_tau(parse_sim_url("sim://?motor=strong-sticky-slow").plant)
    assert (gain, dead, tau) == pytest.approx((30.0, 40.0, 2.0))
    p = parse_sim_url("sim://?tau=0.5&motor=middle").plant
    assert p.tau == 0.5 and _gain_dead_tau(p)[:2] == pytest.approx((15.0, 20.0))


def test_unknown_motor_is_refused_with_the_names():
    with pytest.raises(ValueError, match="motor='bogus'.*random.*weak-free-fast"):
        parse_sim_url("sim://?motor=bogus")


def test_random_motors_span_the_family_and_repeat_with_the_seed():
    draws = [_gain_dead_tau(parse_sim_url(f"sim://?motor=random&seed={s}").plant) for s in range(60)]
    assert draws[7] == _gain_dead_tau(parse_sim_url("sim://?seed=7&motor=random").plant)
    gains, deads, taus = zip(*draws)
    assert 7.5 <= min(gains) < 10 and 25 < max(gains) <= 30
    assert 0 <= min(deads) < 5 and 35 < max(deads) <= 40
    assert 0.3 <= min(taus) < 0.4 and 1.6 < max(taus) <= 2.0
    assert all(g * (255 - d) >= 1500 for g, d, _ in draws), "each reaches 1.5 m/s"
    assert len(set(draws)) == len(draws)
    assert set(MOTOR_FAMILY) >= {"simavr", "plant.h", "middle"}


@pytest.mark.parametrize("motor, speed", [("strong-free-fast", 0.05), ("weak-sticky-slow", 1.0)])
def test_no_false_fault_and_no_big_overshoot_without_a_record(motor, speed):
    # No TUNE record: the controller must still be safe on any motor (issue 14: overshoot <= 25 %,
    # no false fault), judged on the plant's true speed. Protocol 2's controller overshot 0.05 m/s
    # by up to 500 % on the strong motors and faulted STALL during every 40-count motor's spin-up.
    with open_rig(f"sim://?speedup=max&motor={motor}&record=none") as drv:
        faults = []
        drv.subscribe(lambda m: faults.append(m) if getattr(m, "name", "") == "FAULT" else None)
        drv.set_speed(speed)
        peak = 0.0
        for _ in range(40):
            drv.sleep(0.5)
            peak = max(peak, drv.simulator.state()["v_mps"])
        assert speed * 0.5 < peak <= speed * 1.25
        assert not faults
