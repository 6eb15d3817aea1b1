"""Model (paper sections 2-3): detector calibration, kernels against references, Algorithm 1 against
an independent implementation, Theorem 1 and the product form, the field of view, config errors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from uavsearch.model import kernels, kernels_jit
from uavsearch.model.belief import (
    DetectionEvent,
    belief_update,
    conditional_tables,
    correlation_kernel,
    detection_probability,
    field_of_view,
    product_form_posterior,
    update_window,
    voronoi_owner,
)
from uavsearch.model.params import SearchParams


def test_detector_calibration_matches_table3() -> None:
    p = SearchParams()
    assert p.amplitude == pytest.approx(126.92, abs=0.01)
    assert detection_probability(p.r_max, p) == pytest.approx(0.95, abs=1e-12)
    assert detection_probability(7.0, p) == pytest.approx(0.761, abs=1e-3)
    assert detection_probability(8.0, p) == pytest.approx(0.541, abs=1e-3)
    d = np.linspace(0, 20, 200)
    pd = detection_probability(d, p)
    assert np.all(np.diff(pd) <= 1e-15) and pd[-1] > p.p_fa
    # d_min caps the SNR: every d below d_min behaves as d_min
    assert detection_probability(0.1, p) == detection_probability(p.d_min, p)


def _independent_update(
    prior: np.ndarray,
    events: list[tuple[int, int, int, float, float]],
    prm: dict,
    clip: float | None,
) -> np.ndarray:
    """Equations (1)-(3) and Algorithm 1 written out cell by cell, straight from the paper."""
    m, n = prior.shape
    pb = 1.0 - (1.0 - 1.0 / (m * n)) ** prm["s"]
    u = prior.astype(float).copy()
    for ni, mj, z, pd, pf in events:
        for i in range(m):
            for j in range(n):
                if (i, j) == (ni, mj):
                    l1, l0 = 1.0, 0.0
                else:
                    d = math.sqrt((i - ni) ** 2 + (j - mj) ** 2)
                    kap = prm["eta"] * math.exp(-((d - prm["r"]) ** 2) / (2 * prm["sigma"] ** 2))
                    l1 = (pb + kap) / (1 + kap)
                    l0 = pb / (1 + kap)
                d1 = l1 * pd + (1 - l1) * pf
                d0 = l0 * pd + (1 - l0) * pf
                a, b = (d1, d0) if z == 1 else (1 - d1, 1 - d0)
                v = a * u[i, j] / (a * u[i, j] + b * (1 - u[i, j]))
                if clip is not None:
                    v = min(max(v, clip), 1 - clip)
                u[i, j] = v
    return u


def _independent_pd(d: float, beta: float, r_max: float, pf: float, d_min: float) -> float:
    from statistics import NormalDist

    def qinv(x: float) -> float:
        return NormalDist().inv_cdf(1 - x)

    amp = r_max**beta * (qinv(pf) - qinv(0.95))
    return 1 - NormalDist().cdf(qinv(pf) - amp / max(d, d_min) ** beta)


@pytest.mark.parametrize(
    "grid,eta,r,sigma,s,beta,r_max,pf",
    [((7, 11), 1.3, 2.0, 1.4, 2, 2.0, 6.0, 0.03), ((13, 5), 0.5, 4.5, 3.0, 5, 1.5, 4.0, 0.1)],
)
@pytest.mark.parametrize("clip", [True, False])
def test_public_api_matches_independent_implementation(grid, eta, r, sigma, s, beta, r_max, pf, clip) -> None:
    params = SearchParams(
        grid_size=grid, eta=eta, r=r, sigma=sigma, n_targets=s, beta=beta, r_max=r_max, p_fa=pf
    )
    rng = np.random.default_rng(3)
    prior = rng.uniform(0.01, 0.7, size=grid)
    events = []
    for _ in range(12):
        c = (int(rng.integers(grid[0])), int(rng.integers(grid[1])))
        d = float(rng.uniform(0, r_max))
        pd = _independent_pd(d, beta, r_max, pf, params.d_min)
        assert detection_probability(d, params) == pytest.approx(pd, rel=1e-9)
        events.append((c[0], c[1], int(rng.integers(2)), pd, pf))
    ours = belief_update(
        prior,
        [DetectionEvent(cell=(e[0], e[1]), z=e[2], pd=e[3], pf=e[4]) for e in events],
        params,
        clip=clip,
    )
    ref = _independent_update(
        prior, events, {"eta": eta, "r": r, "sigma": sigma, "s": s}, 1e-6 if clip else None
    )
    np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=0)
    assert not np.shares_memory(ours, prior)


def test_belief_update_out_in_place_and_errors() -> None:
    params = SearchParams(grid_size=(6, 4))
    p = np.full((6, 4), 0.2)
    e = [DetectionEvent(cell=(1, 2), z=1, pd=0.9, pf=0.03)]
    expected = belief_update(p, e, params)
    res = belief_update(p, e, params, out=p)
    assert res is p
    np.testing.assert_array_equal(p, expected)
    with pytest.raises(ValueError, match="outside grid_size"):
        belief_update(p, [DetectionEvent(cell=(6, 0), z=0, pd=0.9, pf=0.03)], params)
    with pytest.raises(ValueError, match="shape"):
        belief_update(np.zeros((4, 6)), e, params)


_events = st.lists(
    st.tuples(
        st.integers(0, 8),
        st.integers(0, 6),
        st.integers(0, 1),
        st.floats(0.5, 0.99),
        st.floats(0.01, 0.2),
    ),
    min_size=1,
    max_size=8,
)


@settings(max_examples=60, deadline=None)
@given(events=_events, perm_seed=st.integers(0, 2**32 - 1))
def test_theorem1_order_invariance_unclipped(events, perm_seed) -> None:
    params = SearchParams(grid_size=(9, 7))
    prior = np.linspace(0.02, 0.6, 63).reshape(9, 7)
    evs = [DetectionEvent(cell=(a, b), z=z, pd=pd, pf=pf) for a, b, z, pd, pf in events]
    perm = np.random.default_rng(perm_seed).permutation(len(evs))
    one = belief_update(prior, evs, params, clip=False)
    two = belief_update(prior, [evs[i] for i in perm], params, clip=False)
    np.testing.assert_allclose(one, two, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(one, product_form_posterior(prior, evs, params), rtol=1e-7, atol=1e-12)


def test_clipping_bounds_and_its_order_effect_is_real() -> None:
    params = SearchParams(grid_size=(5, 5))
    prior = np.full((5, 5), 0.5)
    strong = [DetectionEvent(cell=(2, 2), z=0, pd=1.0, pf=0.03)]
    out = belief_update(prior, strong, params)
    assert out.min() >= params.clip and out.max() <= 1 - params.clip
    assert belief_update(prior, strong, params, clip=False)[2, 2] == 0.0


@settings(max_examples=60, deadline=None)
@given(
    rows=st.integers(1, 30),
    cols=st.integers(1, 30),
    seed=st.integers(0, 10**6),
    z=st.integers(0, 1),
    pd=st.floats(0.0, 1.0),
    pf=st.floats(0.001, 0.3),
    clip=st.booleans(),
    window=st.booleans(),
)
def test_numba_kernel_and_numpy_twin_give_the_same_bits(rows, cols, seed, z, pd, pf, clip, window) -> None:
    """The two backends of `uavsearch.model.kernels` must agree exactly (not closely): an agent process runs
    the numpy twin, the simulators the numba kernel, and a trial must not depend on which."""
    params = SearchParams(grid_size=(rows, cols), n_targets=1, eta=1.1, r=2.5, sigma=1.7)
    l1, l0 = conditional_tables(params)
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.001, 0.999, size=(rows, cols))
    n, m = int(rng.integers(rows)), int(rng.integers(cols))
    lo, hi = (1e-6, 1 - 1e-6) if clip else (0.0, 1.0)
    win = update_window((n, m), params) if window else (0, -1, 0, -1)
    a, b = p.copy(), p.copy()
    kernels_jit.belief_update(a, n, m, z, pd, pf, l1, l0, lo, hi, *win)
    kernels.belief_update_reference(b, n, m, z, pd, pf, l1, l0, lo, hi, *win)
    np.testing.assert_array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(
    rows=st.integers(5, 40),
    cols=st.integers(5, 40),
    seed=st.integers(0, 10**6),
    waypoints=st.integers(0, 20),
    active_share=st.floats(0.0, 1.0),
)
def test_no_detection_kernel_and_twin_give_the_same_bits(rows, cols, seed, waypoints, active_share) -> None:
    from uavsearch.model.planning import fov_templates

    params = SearchParams(grid_size=(rows, cols))
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 0.95, size=(rows, cols))
    active = rng.uniform(size=(rows, cols)) < active_share
    wx = rng.integers(-3, rows + 3, size=waypoints)  # some waypoints near or past the edge
    wy = rng.integers(-3, cols + 3, size=waypoints)
    t = fov_templates(params)
    a = kernels_jit.no_detection(p, active, wx, wy, t.off_i, t.off_j, t.off_pd, t.starts)
    b = kernels.no_detection_reference(p, active, wx, wy, t.off_i, t.off_j, t.off_pd, t.starts)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (waypoints, len(t.starts) - 1)


def test_a_trial_is_the_same_on_either_kernel_backend() -> None:
    """The whole trial (every belief update and waypoint choice) is bit-identical on the numpy twins,
    which is what lets an agent process run without numba."""
    from uavsearch.sim.lockstep import run_trial
    from uavsearch.sim.scenes import generate_scene

    scene = generate_scene("A", 12)
    assert kernels.backend() == "numba"
    jit = run_trial(scene, "proposed").model_dump()
    try:
        kernels.set_backend("numpy")
        twin = run_trial(scene, "proposed").model_dump()
    finally:
        kernels.set_backend("numba")
    assert twin == jit
    assert jit["targets_found"] > 0
    with pytest.raises(ValueError, match="'cuda'"):
        kernels.set_backend("cuda")


@settings(max_examples=50, deadline=None)
@given(x=st.integers(0, 39), y=st.integers(0, 39), psi=st.floats(0, 2 * math.pi))
def test_field_of_view_is_the_sector_of_eq6(x, y, psi) -> None:
    p = SearchParams()
    i, j, d = field_of_view((x, y), psi, p)
    cells = set(zip(i.tolist(), j.tolist(), strict=True))
    assert (x, y) in cells  # the cell under the UAV is visible
    brute = set()
    for a, b in itertools.product(range(40), range(40)):
        rx, ry = a - x, b - y
        nr = math.hypot(rx, ry)
        if (
            nr <= p.r_max + 1e-9
            and rx * math.cos(psi) + ry * math.sin(psi) >= nr * math.cos(p.theta / 2) - 1e-9
        ):
            brute.add((a, b))
    assert cells == brute
    np.testing.assert_allclose(d, np.hypot(i - x, j - y))
    fi, fj, _ = field_of_view((x + 0.4, y - 0.3), psi + math.pi, p)  # off-centre, facing away
    assert (x, y) in set(zip(fi.tolist(), fj.tolist(), strict=True))


def test_voronoi_regions_partition_the_grid() -> None:
    owner = voronoi_owner([(3, 3), (10, 2), (4, 9)], (12, 12))
    assert owner.shape == (12, 12) and set(np.unique(owner)) == {0, 1, 2}
    assert owner[3, 3] == 0 and owner[10, 2] == 1 and owner[4, 9] == 2


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"eta": -1}, "eta"),
        ({"sigma": 0}, "sigma"),
        ({"p_fa": 0.7}, "p_fa"),
        ({"n_r": 0}, "n_r"),
        ({"grid_size": (0, 5)}, "grid_size"),
        ({"d_com": "far"}, "d_com"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_bad_config_values_are_refused_naming_the_field(kwargs, field) -> None:
    with pytest.raises(ValidationError) as exc:
        SearchParams(**kwargs)
    assert field in str(exc.value)


@settings(max_examples=30, deadline=None)
@given(events=_events, tol=st.sampled_from([1e-3, 1e-6, 1e-9]), clip=st.booleans())
def test_kernel_tolerance_window_error_is_bounded(events, tol, clip) -> None:
    """Paper section 3 (Algorithm 1 with the correlation kernel (1)): the windowed update (only cells
    with kappa >= tol) stays within the proven bound of the full one."""
    from uavsearch.model.belief import kernel_radius, window_error_bound

    full = SearchParams(grid_size=(40, 33), n_targets=3)
    win = full.model_copy(update={"kernel_tol": tol})
    rad = kernel_radius(win)
    assert rad is not None and float(correlation_kernel(rad, win)) < tol
    prior = np.linspace(0.01, 0.7, 40 * 33).reshape(40, 33)
    evs = [DetectionEvent(cell=(a * 4, b * 4), z=z, pd=pd, pf=pf) for a, b, z, pd, pf in events]
    a = belief_update(prior, evs, full, clip=clip)
    b = belief_update(prior, evs, win, clip=clip)
    # odds move by at most prod(1 + eps_e); |dp| <= p(1-p) |d log odds| <= |d log odds| / 4
    bound = 0.25 * sum(math.log1p(window_error_bound(e, win)) for e in evs) + 1e-12
    assert np.max(np.abs(a - b)) <= bound
    if rad < 20:
        assert kernel_radius(full) is None
