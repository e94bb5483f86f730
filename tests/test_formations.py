"""Template geometry: counts, spacings, angles, layers, frames."""

import math

import numpy as np
import pytest

from swarmshape.model import formations as f


@pytest.mark.parametrize("n", [1, 2, 7, 119, 500])
def test_v_geometry(n):
    v = f.v_formation(n, angle_deg=60, layers=3, layer_spacing_m=50, spacing_m=100)
    assert v.offsets.shape == (n, 3)
    # each slot lies on an arm at 30 deg from the rear axis, at a multiple of 100 m from the apex
    horizontal = v.offsets[:, :2]
    reach = np.linalg.norm(horizontal, axis=1)
    np.testing.assert_allclose(reach / 100, np.round(reach / 100), atol=1e-9)
    angle = np.degrees(np.arctan2(np.abs(horizontal[:, 1]), -horizontal[:, 0]))
    np.testing.assert_allclose(angle, 30.0)
    assert set(np.unique(v.offsets[:, 2])) <= {0.0, 50.0, 100.0}
    counts = np.bincount((v.offsets[:, 2] / 50).astype(int), minlength=3)
    assert counts.max() - counts[counts > 0].min() <= 1  # spread evenly over layers
    assert np.unique(v.offsets, axis=0).shape[0] == n  # no two slots coincide


def test_circle_rings_equal_arc_spacing():
    c = f.circle_formation(119, layers=3, layer_spacing_m=50, radius_m=200, radius_step_m=200)
    radius = np.linalg.norm(c.offsets[:, :2], axis=1)
    np.testing.assert_allclose(np.sort(np.unique(np.round(radius, 6))), [200, 400, 600])
    counts = [np.sum(np.isclose(radius, r)) for r in (200, 400, 600)]
    assert sum(counts) == 119 and counts == sorted(counts)
    arcs = [2 * math.pi * r / k for r, k in zip((200, 400, 600), counts)]
    assert max(arcs) / min(arcs) < 1.1
    np.testing.assert_allclose(np.unique(c.offsets[:, 2]), [0, 50, 100])


def test_lines_geometry():
    lines = f.lines_formation(119, lines=3, line_spacing_m=50, spacing_m=100)
    np.testing.assert_allclose(np.unique(lines.offsets[:, 1]), [-50, 0, 50])
    for y in (-50, 0, 50):
        x = np.sort(lines.offsets[lines.offsets[:, 1] == y, 0])[::-1]
        np.testing.assert_allclose(np.diff(x), -100)
        assert x[0] == -100
    assert (lines.offsets[:, 0] < 0).all()


def test_grid_and_sphere():
    g = f.grid_formation(25, columns=5, spacing_m=10)
    assert g.offsets.shape == (25, 3) and np.unique(g.offsets[:, 1]).size == 5
    s = f.sphere_formation(200, radius_m=150)
    np.testing.assert_allclose(np.linalg.norm(s.offsets, axis=1), 150)
    from scipy.spatial.distance import pdist
    d = pdist(s.offsets)
    assert d.min() > 0.5 * np.sqrt(4 * np.pi * 150**2 / 200)  # near-uniform


@pytest.mark.parametrize("call,message", [
    (lambda: f.v_formation(0), "n_slots"),
    (lambda: f.v_formation(5, spacing_m=-1), "spacing_m"),
    (lambda: f.v_formation(5, angle_deg=180), "angle_deg"),
    (lambda: f.circle_formation(5, radius_m=float("nan")), "radius_m"),
    (lambda: f.lines_formation(5, lines=0), "lines"),
    (lambda: f.custom_formation([[0, 0]]), "offsets"),
    (lambda: f.custom_formation([[0, 0, float("inf")]]), "offsets"),
])
def test_bad_parameters(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_slot_positions_projection_and_heading():
    v = f.v_formation(4)
    leader, velocity = np.array([10.0, 20.0, 30.0]), np.array([0.0, 5.0, 0.0])
    yaw = f.heading_yaw(velocity)
    assert yaw == pytest.approx(math.pi / 2)
    slots = f.slot_positions(v, leader, velocity, 2.0, yaw)
    projected = leader + velocity * 2.0
    # rear of the V points against the velocity: every slot is behind (smaller y)
    assert (slots[:, 1] < projected[1]).all()
    np.testing.assert_allclose(np.linalg.norm(slots - projected, axis=1), np.linalg.norm(v.offsets, axis=1))
    assert f.heading_yaw(np.zeros(3), fallback_rad=0.3) == 0.3
