"""Design spaces: constraints hold by construction, bounds are exact, errors are clear."""

import math

import numpy as np
import pytest
import torch
from pendular.train.constraints import make_design_space

from pendular_envs import ROBOTS, AcrobotDesign, PendulumDesign

PRESETS = [(robot, preset) for robot in ROBOTS.values() for preset in robot.constraint_names()]


def test_pendulum_paper_preset_keeps_inertia_and_bounds():
    space = make_design_space(PendulumDesign, PendulumDesign(1.0, 2.0), "paper")
    assert space.free_names == ("m",)
    phi = torch.tensor([[0.05], [0.1295], [1.0], [20.0]], dtype=torch.float64)
    d = space.to_design(phi)
    np.testing.assert_allclose((d.m * d.l**2).numpy(), 4.0, rtol=1e-12)
    assert float(d.l[1]) == pytest.approx(math.sqrt(4 / 0.1295))


def test_acrobot_paper_preset_matches_authors_reparameterization():
    # FACTS: the authors' final design (7.957, 0.762, 0.709, 2.291) from l1 = 0.709
    space = make_design_space(AcrobotDesign, AcrobotDesign(4.0, 1.0, 1.0, 2.0), "paper")
    d = space.to_design(torch.tensor([0.709], dtype=torch.float64))
    assert [round(float(getattr(d, n)), 3) for n in d.names()] == [7.957, 0.762, 0.709, 2.291]
    for phi in space.grid(25):
        fd = space.to_design(torch.tensor(phi, dtype=torch.float64))
        dd = AcrobotDesign(**{n: float(getattr(fd, n)) for n in fd.names()})
        assert space.max_violation(dd) < 1e-9
        for name, (lo, hi) in space.bounds.items():
            assert lo <= getattr(dd, name) <= hi


def test_free_box_is_preimage_of_bounds():
    bounds = {"m1": [0.5, 10.0], "m2": [0.2, 3.0], "l1": [0.2, 2.5], "l2": [0.5, 2.8]}
    space = make_design_space(AcrobotDesign, AcrobotDesign(4.0, 1.0, 1.0, 2.0), "paper", bounds)
    lo, hi = space.free_lower[0], space.free_upper[0]
    # just outside the box some derived parameter leaves its bounds; inside none does
    for phi, inside in [(lo, True), (hi, True), (lo - 1e-6, False), (hi + 1e-6, False)]:
        fields = space._to_fields(torch.tensor([phi], dtype=torch.float64), space.invariants)
        ok = all(bounds[n][0] - 1e-12 <= float(v) <= bounds[n][1] + 1e-12 for n, v in fields.items())
        assert ok == inside


def test_projection_and_active_bounds():
    space = make_design_space(PendulumDesign, PendulumDesign(1.0, 2.0), "paper", {"m": [0.5, 2.0]})
    phi = torch.tensor([[0.1]], dtype=torch.float64)
    space.project(phi)
    assert float(phi) == 0.5
    d = space.to_design(phi)
    design = PendulumDesign(float(d.m), float(d.l))
    assert space.active_bounds(design) == ["m>=0.5"]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"preset": "bogus"}, "constraint"),
        ({"bounds": {"q": [0, 1]}}, "unknown design parameter"),
        ({"bounds": {"m": [2.0, 1.0]}}, "bounds for m"),
        ({"bounds": {"m": [-1.0, 1.0]}}, "bounds for m"),
        ({"bounds": {"m": [2.0, 3.0]}}, "outside its bounds"),
    ],
)
def test_bad_input(kwargs, match):
    args = {"preset": "paper", "bounds": None, **kwargs}
    with pytest.raises(ValueError, match=match):
        make_design_space(PendulumDesign, PendulumDesign(1.0, 2.0), args["preset"], args["bounds"])


def test_infeasible_bounds_rejected():
    # l1 + l2 = 3 with l1 >= 1 and l2 >= 2 leaves only l1 = 1 exactly ... make it empty
    with pytest.raises(ValueError, match="no feasible design|outside its bounds"):
        make_design_space(
            AcrobotDesign, AcrobotDesign(4.0, 1.0, 1.0, 2.0), "paper", {"l1": [0.99, 1.01], "l2": [2.02, 3.0]}
        )


@pytest.mark.parametrize(("robot", "preset"), PRESETS, ids=[f"{r.name}-{p}" for r, p in PRESETS])
def test_numpy_map_has_torch_bits_and_its_jacobian_equals_reverse_mode(robot, preset):
    space = make_design_space(robot.design_cls, robot.design_cls(), preset)
    names = robot.design_cls.names()
    phi = np.vstack([space.sample(4, np.random.default_rng(3)), space.free_lower, space.free_upper])
    p = torch.tensor(phi, dtype=torch.float64, requires_grad=True)
    ref = space.to_design(p)
    fast = space.numpy_design(phi)
    for name in names:
        assert np.array_equal(getattr(fast, name), getattr(ref, name).detach().numpy()), name
    rows = [[getattr(d, n) for n in names] for d in space.designs(phi)]
    assert rows == np.stack([getattr(fast, n) for n in names], -1).tolist()
    assert all(isinstance(v, float) for row in rows for v in row)

    # rows are independent: the gradient of a field's sum is each row's derivative (a field
    # held constant, such as the cart-pole's cart mass, has none)
    def row_gradients(value: torch.Tensor) -> np.ndarray:
        if not value.requires_grad:
            return np.zeros_like(phi)
        return torch.autograd.grad(value.sum(), p, retain_graph=True)[0].numpy()

    jac = np.stack([row_gradients(getattr(ref, n)) for n in names], 1)
    assert space.jacobian(phi).shape == (len(phi), len(names), space.dim)
    np.testing.assert_allclose(space.jacobian(phi), jac, rtol=1e-13, atol=1e-14 * np.abs(jac).max())


@pytest.mark.parametrize("phi", [[[math.nan]], [[-1.0]]])
def test_undefined_design_is_refused_naming_the_field(phi):
    space = make_design_space(PendulumDesign, PendulumDesign(1.0, 2.0), "paper")
    with pytest.raises(ValueError, match=r"PendulumDesign\.(m|l) is undefined \(NaN\) at the free parameters"):
        space.designs(np.array(phi))
