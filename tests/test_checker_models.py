"""The compiled vehicle models of CommonRoad's feasibility test are the checker's own, bit for bit
(avctl.report.checker_models): the right-hand sides on random states of every branch, and the
feasibility test's answers (feasible, the inputs it reconstructs) on trajectories with infeasible steps."""

import numpy as np
import pytest

pytest.importorskip("commonroad_dc")
from commonroad.common.solution import VehicleModel, VehicleType  # noqa: E402
from commonroad.scenario.trajectory import Trajectory  # noqa: E402
from commonroad_dc.feasibility.feasibility_checker import trajectory_feasibility  # noqa: E402
from commonroad_dc.feasibility.vehicle_dynamics import VehicleDynamics  # noqa: E402

from avctl.report.checker_models import checker_dynamics  # noqa: E402

MODELS = [(m, v) for m in (VehicleModel.ST, VehicleModel.KS) for v in VehicleType if v != VehicleType.TRUCK]


def _states(rng, dynamics, n):
    """Random states, a third below 0.1 m/s (the ST model's kinematic branch), some at the steering
    and speed limits exactly (the constraints' branches)."""
    size = len(dynamics.state_to_array(dynamics.convert_initial_state(_initial()))[0])
    x = rng.normal(size=(n, size)) * np.array([10, 10, 0.5, 15, 3, 1, 0.3])[:size]
    x[::3, 3] = rng.normal(size=len(x[::3])) * 0.1
    steering, longitudinal = dynamics.parameters.steering, dynamics.parameters.longitudinal
    x[1::7, 2] = steering.max
    x[2::7, 2] = steering.min
    x[3::11, 3] = longitudinal.v_max
    x[4::11, 3] = longitudinal.v_min
    x[5::11, 3] = longitudinal.v_switch
    u = rng.normal(size=(n, 2)) * np.array([0.5, 8.0])
    u[6::13] = [steering.v_max, longitudinal.a_max]
    u[7::13] = [steering.v_min, -longitudinal.a_max]
    u[8::13] = 0.0
    return x, u


def _initial():
    from commonroad.scenario.state import InitialState

    return InitialState(position=np.array([0.0, 0.0]), orientation=0.3, velocity=8.0, yaw_rate=0.0, slip_angle=0.0,
                        time_step=0, acceleration=0.0)  # fmt: skip


@pytest.mark.parametrize(("model", "vehicle"), MODELS)
def test_the_compiled_right_hand_side_is_the_checkers_bit_for_bit(model, vehicle):
    own, compiled = VehicleDynamics.from_model(model, vehicle), checker_dynamics(model, vehicle)
    assert type(compiled) is not type(own) and isinstance(compiled, type(own))
    x, u = _states(np.random.default_rng(int(vehicle.value) + 10 * (model == VehicleModel.KS)), own, 20_000)
    for xk, uk in zip(x, u, strict=True):
        theirs, ours = own.dynamics(0.0, xk, uk), compiled.dynamics(0.0, xk, uk)
        assert len(ours) == len(theirs)
        assert all(a == b for a, b in zip(theirs, ours, strict=True)), (xk, uk, np.array(theirs) - ours)
        assert compiled.violates_friction_circle(xk, uk) == own.violates_friction_circle(xk, uk)
    with pytest.raises(IndexError):  # a state too short for the model fails as in the checker's own
        compiled.dynamics(0.0, x[0][:4], u[0])
    assert list(compiled.input_bounds.lb) == list(own.input_bounds.lb)
    assert list(compiled.input_bounds.ub) == list(own.input_bounds.ub)


def test_other_models_and_a_vehicle_missing_parameters_are_the_checkers_own():
    own = checker_dynamics(VehicleModel.PM, VehicleType.BMW_320i)
    assert type(own) is type(VehicleDynamics.from_model(VehicleModel.PM, VehicleType.BMW_320i))
    truck = checker_dynamics(VehicleModel.ST, VehicleType.TRUCK)  # no tyre parameters
    assert type(truck) is type(VehicleDynamics.from_model(VehicleModel.ST, VehicleType.TRUCK))


@pytest.mark.parametrize("model", [VehicleModel.ST, VehicleModel.KS])
def test_the_feasibility_test_answers_as_the_checkers_own_also_on_infeasible_steps(model):
    # A trajectory the checker's own model drives (inputs within its bounds, a slow stretch
    # included), then every fifth state moved by up to 10 cm and 0.05 rad: some steps fail.
    rng = np.random.default_rng(7)
    own = VehicleDynamics.from_model(model, VehicleType.BMW_320i)
    x = own.state_to_array(own.convert_initial_state(_initial()))[0]
    states = [own.array_to_state(x, 0)]
    for k in range(1, 31):
        u = np.array([rng.uniform(-0.3, 0.3), -4.0 if 10 <= k < 16 else rng.uniform(-2.0, 2.0)])
        x = own.forward_simulation(x, u, 0.1, throw=False)
        assert x is not None
        states.append(own.array_to_state(x, k))
    for k in range(3, 31, 5):
        states[k].position = states[k].position + rng.uniform(-0.1, 0.1, 2)
        states[k].orientation += rng.uniform(-0.05, 0.05)
    answers = []
    for dynamics in (own, checker_dynamics(model, VehicleType.BMW_320i)):
        for a, b in ((0, 31), (0, 3), (2, 9)):  # the whole, and pieces as the verdict cuts them
            ok, inputs = trajectory_feasibility(Trajectory(a, states[a:b]), dynamics, 0.1)
            answers.append((ok, [tuple(sorted(vars(s).items())) for s in inputs.state_list]))
    theirs, ours = answers[:3], answers[3:]
    assert ours == theirs
    assert theirs[0][0] is False and theirs[1][0] is True  # both kinds of step were tested
