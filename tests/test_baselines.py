"""The baselines' laws (jaxherd.controllers.baselines): hand values and invariants."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from jaxherd import controllers, geometry, sim, stats
from jaxherd.controllers import Observation, baselines, dual_stage
from jaxherd.types import CAPTURE, ESCORT, Config

F = np.float32

# Jitted once per shape: eager dispatch of every small op costs more than compiling these.
pursuit = jax.jit(baselines.pursuit)
arc_drive = jax.jit(baselines.arc_drive)
edge_points = jax.jit(baselines.edge_points)
edge_point_tracking = jax.jit(baselines.edge_point_tracking)


def close(a, b, tol=1e-5):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b, F), rtol=tol, atol=tol)


# --- pursuit -------------------------------------------------------------------------------------

def test_pursuit_hand_values():
    x_A = jnp.array([3.0, 4.0])
    x_D = jnp.array([[0.0, 0.0], [3.0, 0.0], [6.0, 8.0], [3.0, 4.0]])
    # (3, 4) / 5 * 2; (0, 4) / 4 * 2; (-3, -4) / 5 * 2; on the attacker: no heading, no motion.
    close(pursuit(x_A, x_D, 2.0), [[1.2, 1.6], [0.0, 2.0], [-1.2, -1.6], [0.0, 0.0]])


def test_pursuit_points_at_the_attacker_at_full_speed():
    rng = np.random.default_rng(0)
    x_A = jnp.asarray(rng.uniform(-5, 5, (64, 2)), jnp.float32)
    x_D = jnp.asarray(rng.uniform(-5, 5, (64, 5, 2)), jnp.float32)
    V_D = jnp.asarray(rng.uniform(0.5, 4.0, 64), jnp.float32)
    u = np.asarray(jax.jit(jax.vmap(baselines.pursuit))(x_A, x_D, V_D))
    to_A = np.asarray(x_A)[:, None, :] - np.asarray(x_D)
    speed = np.linalg.norm(u, axis=-1)
    close(speed, np.broadcast_to(np.asarray(V_D)[:, None], speed.shape))
    cross = u[..., 0] * to_A[..., 1] - u[..., 1] * to_A[..., 0]
    close(cross / np.linalg.norm(to_A, axis=-1), np.zeros_like(cross), tol=1e-4)
    assert np.all(np.sum(u * to_A, axis=-1) > 0)


# --- arc drive -----------------------------------------------------------------------------------

# Safe area due east of the attacker at the origin, so "behind" is west, b = (-1, 0), and the
# bearing is counted from west counter-clockwise (west -> south -> east): T b = (0, -1).
X_A = jnp.array([0.0, 0.0])
X_T = jnp.array([10.0, 0.0])
SOUTH_WEST_NORTH = jnp.array([[0.0, -2.0], [-2.0, 0.0], [0.0, 2.0]])


@jax.jit
def arc_geometry(x_A, x_D, x_T):
    n = x_D.shape[0]
    return (baselines.arc_bearings(x_A, x_D, x_T), baselines.arc_slots(x_A, x_D, x_T),
            baselines.arc_angles(n, math.pi / 4), baselines.arc_stations(x_A, x_T, n, 1.0, math.pi / 4))


def test_arc_bearings_and_slots_by_hand():
    bearings, slots, angles, stations = arc_geometry(X_A, SOUTH_WEST_NORTH, X_T)
    close(bearings, [math.pi / 2, 0.0, -math.pi / 2])
    np.testing.assert_array_equal(slots, [2, 1, 0])
    close(angles, [-math.pi / 4, 0.0, math.pi / 4])
    # R = 1, Phi = pi/4: slot 0 at bearing -pi/4 (north-west), slot 2 at +pi/4 (south-west).
    h = math.sqrt(0.5)
    close(stations, [[-h, h], [-1.0, 0.0], [-h, -h]])


def test_arc_drive_hand_values():
    # R = 1, Phi = pi/4, K = 1, no saturation. West (slot 1, theta 0, r 2): radial only,
    # K (R - r) e_r = -1 * (-1, 0). South (slot 2, theta pi/4, phi pi/2, e_theta = (1, 0)):
    # -1 * (0, -1) + 2 (pi/4 - pi/2) (1, 0). North mirrors south.
    u = arc_drive(X_A, SOUTH_WEST_NORTH, X_T, 100.0, 1.0, math.pi / 4, 1.0)
    close(u, [[-math.pi / 2, 1.0], [1.0, 0.0], [-math.pi / 2, -1.0]])
    # Saturated at V_D = 1: the south defender's (-pi/2, 1) scaled to unit length.
    u1 = arc_drive(X_A, SOUTH_WEST_NORTH, X_T, 1.0, 1.0, math.pi / 4, 1.0)
    norm = math.hypot(math.pi / 2, 1.0)
    close(u1[0], [-math.pi / 2 / norm, 1.0 / norm])
    close(u1[1], [1.0, 0.0])


def test_arc_drive_rests_on_its_stations_and_is_equivariant():
    rng = np.random.default_rng(1)
    x_A, x_T = jnp.array([1.0, -2.0]), jnp.array([-3.0, 5.0])
    stations = jax.jit(baselines.arc_stations, static_argnums=2)(x_A, x_T, 5, 0.7, 1.1)
    order = jnp.asarray(rng.permutation(5))
    close(arc_drive(x_A, stations[order], x_T, 3.0, 0.7, 1.1, 4.0), np.zeros((5, 2)), tol=1e-5)

    # A rotation and a translation of the whole scene rotate every command.
    x_D = jnp.asarray(rng.uniform(-4, 4, (5, 2)), jnp.float32)
    c, s = math.cos(0.8), math.sin(0.8)
    rot = jnp.array([[c, -s], [s, c]])
    shift = jnp.array([2.5, -1.0])

    def moved(p):
        return p @ rot.T + shift

    u = arc_drive(x_A, x_D, x_T, 3.0, 0.7, 1.1, 4.0)
    u_moved = arc_drive(moved(x_A), moved(x_D), moved(x_T), 3.0, 0.7, 1.1, 4.0)
    close(u_moved, u @ rot.T, tol=1e-4)
    assert np.all(np.linalg.norm(np.asarray(u), axis=-1) <= 3.0 + 1e-5)


def arc_on_the_attacker(x_D):
    return baselines.arc_drive(X_A, x_D, X_T, 3.0, 1.0, math.pi / 4, 2.0)


ON_THE_ATTACKER = SOUTH_WEST_NORTH.at[1].set(X_A)  # one defender on the attacker: bearing 0, e_r = 0


def test_arc_drive_gradient_at_the_attacker_is_finite():
    grad = jax.jit(jax.grad(lambda x: jnp.sum(arc_on_the_attacker(x) ** 2)))(ON_THE_ATTACKER)
    assert np.all(np.isfinite(np.asarray(grad)))


@pytest.mark.slow  # the eager run compiles every primitive once (about 4 s on a contended core)
def test_arc_drive_jit_equals_eager():
    close(jax.jit(arc_on_the_attacker)(ON_THE_ATTACKER), arc_on_the_attacker(ON_THE_ATTACKER))


# --- edge-point tracking (the formation-only baseline's escort) ----------------------------------

H = 1 / math.sqrt(2)
SQUARE = geometry.beacons(jnp.zeros(2), 1.0, 4)  # (1, 0), (0, 1), (-1, 0), (0, -1)


def test_edge_points_hand_values():
    # Edge 0 runs (1, 0) -> (0, 1): t = (-1, 1)/sqrt 2, n_out = (1, 1)/sqrt 2. The attacker at the
    # centre projects to the middle (0.5, 0.5); (2, -1) falls before the edge's start, (-1, 3) past
    # its end: clipped to the vertices.
    slot = jnp.array([0, 0, 0, 0], jnp.int32)
    for x_A, point in (((0.0, 0.0), (0.5, 0.5)), ((2.0, -1.0), (1.0, 0.0)), ((-1.0, 3.0), (0.0, 1.0))):
        p = edge_points(jnp.asarray(x_A), SQUARE, slot, 0.0)
        close(p, np.broadcast_to(np.asarray(point, F), (4, 2)))
    # A standoff of 0.1 moves the middle point outward along n_out; edge 2 ((-1, 0) -> (0, -1)) is
    # the mirror image.
    p = edge_points(jnp.zeros(2), SQUARE, jnp.array([0, 1, 2, 3], jnp.int32), 0.1)
    d = 0.5 + 0.1 * H
    close(p, [[d, d], [-d, d], [-d, -d], [d, -d]])


@jax.jit
def inner_distances(points, vertices, n_out):
    return jax.vmap(geometry.edge_inner_distances, in_axes=(0, None, None))(points, vertices, n_out)


def test_edge_points_are_the_nearest_points_of_their_edges():
    rng = np.random.default_rng(2)
    vertices = geometry.beacons(jnp.array([0.3, -0.2]), 1.6449, 3)
    _, n_out = geometry.edge_frames(3)
    slot = jnp.array([2, 0, 1], jnp.int32)
    s = np.linspace(0.0, 1.0, 4001)[:, None]
    for _ in range(8):
        x_A = jnp.asarray(rng.uniform(-2.5, 2.5, 2), jnp.float32)
        p = np.asarray(edge_points(x_A, vertices, slot, 0.0))
        for i, k in enumerate(np.asarray(slot)):
            a, b = np.asarray(vertices[k]), np.asarray(vertices[(k + 1) % 3])
            segment = a + s * (b - a)
            best = segment[np.argmin(np.linalg.norm(segment - np.asarray(x_A), axis=-1))]
            close(p[i], best, tol=1e-3)
        # With a standoff, each point lies that far outside its own edge line.
        q = edge_points(x_A, vertices, slot, 0.25)
        inner = inner_distances(q, vertices, n_out)
        close(inner[jnp.arange(3), slot], np.full(3, -0.25), tol=1e-5)


def test_edge_point_tracking_hand_values():
    slot = jnp.array([0, 1, 2, 3], jnp.int32)
    points = edge_points(jnp.zeros(2), SQUARE, slot, 0.0)
    v_F = jnp.array([0.2, 0.0])
    # On its point a defender moves with the fence; 0.5 below it, gain 2 adds (0, 1).
    x_D = points.at[1].add(jnp.array([0.0, -0.5]))
    u = edge_point_tracking(jnp.zeros(2), x_D, SQUARE, slot, v_F, 10.0, 2.0, 0.0)
    close(u, [[0.2, 0.0], [0.2, 1.0], [0.2, 0.0], [0.2, 0.0]])
    # Saturated at V_D = 0.5: (0.2, 1) scaled to length 0.5.
    u = edge_point_tracking(jnp.zeros(2), x_D, SQUARE, slot, v_F, 0.5, 2.0, 0.0)
    close(u[1], np.array([0.2, 1.0]) * 0.5 / math.hypot(0.2, 1.0))


@pytest.mark.parametrize("law", ["pursuit", "arc_drive", "edge_point_tracking"])
def test_laws_vmap_equals_loop(law):
    rng = np.random.default_rng(3)
    x_A = jnp.asarray(rng.uniform(-3, 3, (6, 2)), jnp.float32)
    x_D = jnp.asarray(rng.uniform(-3, 3, (6, 3, 2)), jnp.float32)
    fence = geometry.beacons(jnp.zeros(2), 1.6, 3)
    slot = jnp.array([1, 2, 0], jnp.int32)
    fns = {
        "pursuit": lambda a, d: pursuit(a, d, 3.0),
        "arc_drive": lambda a, d: arc_drive(a, d, X_T, 3.0, 0.6, 1.0, 4.0),
        "edge_point_tracking": lambda a, d: edge_point_tracking(
            a, d, fence, slot, jnp.array([0.1, 0.3]), 3.0, 4.0, 0.2),
    }
    fn = fns[law]
    batched = jax.vmap(fn)(x_A, x_D)
    for e in range(6):
        close(batched[e], fn(x_A[e], x_D[e]))


# --- the registered controllers ------------------------------------------------------------------

def observation(x_A, x_D, x_T=(10.0, 0.0), m=2):
    """An Observation by hand: obstacles far away (distance FAR, as an empty slot reads)."""
    n = len(x_D)
    return Observation(
        t=jnp.float32(0.0), x_A=jnp.asarray(x_A, jnp.float32), x_D=jnp.asarray(x_D, jnp.float32),
        obs_dist=jnp.full((n, m), geometry.FAR, jnp.float32), obs_unit=jnp.zeros((n, m, 2), jnp.float32),
        centres=jnp.zeros((m, 2), jnp.float32), radius=jnp.ones(m, jnp.float32), mask=jnp.zeros(m, bool),
        x_P=jnp.zeros(2, jnp.float32), r_P=jnp.float32(1.0), x_T=jnp.asarray(x_T, jnp.float32),
        r_T=jnp.float32(1.0))


def test_the_baselines_are_registered_and_declare_what_they_have():
    assert {"dual_stage", "pursuit", "arc_drive", "formation_only"} <= set(controllers.names())
    assert controllers.get("pursuit").declares == frozenset()
    assert controllers.get("arc_drive").declares == frozenset()
    assert controllers.get("formation_only").declares == controllers.get("dual_stage").declares
    assert set(controllers.get("arc_drive").params) == {"radius", "half_angle", "gain", "avoid_gain",
                                                        "avoid_range"}
    assert set(controllers.get("formation_only").params) == {"gain", "standoff"}


@pytest.mark.parametrize("name", ["pursuit", "arc_drive", "formation_only"])
def test_the_baselines_pass_the_protocol_check(name, paper_params):
    """The plan-time abstract evaluation: right shapes and dtypes, and only declared report parts."""
    controller = controllers.get(name)
    params = sim.controller_params(controller, paper_params, jnp.float32)
    controllers.check_controller(controller, Config(controller=name), params)


def test_pursuit_and_arc_drive_act_on_their_observation(paper_params):
    obs = observation((0.0, 0.0), [[0.0, -2.0], [-2.0, 0.0], [0.0, 2.0]])
    # The arc drive's own parameters come from params.ctrl: the hand case of
    # test_arc_drive_hand_values, with no obstacle near (F = 0) and V_D = 3.
    own = {"radius": 1.0, "half_angle": math.pi / 4, "gain": 1.0, "avoid_gain": 1.0, "avoid_range": 2.0}
    params = paper_params._replace(ctrl={k: jnp.float32(v) for k, v in own.items()})

    @jax.jit  # both in one program: one compile
    def both(obs, params):
        return tuple(controllers.get(name).act(None, obs, (), params, Config())
                     for name in ("pursuit", "arc_drive"))

    (u_p, cs_p, report_p), (u_a, cs_a, report_a) = both(obs, params)
    close(u_p, [[0.0, 3.0], [3.0, 0.0], [0.0, -3.0]])  # V_D = 3 toward the origin
    close(u_a, [[-math.pi / 2, 1.0], [1.0, 0.0], [-math.pi / 2, -1.0]])  # |u| = 1.86 < V_D: not saturated
    assert cs_p == cs_a == () and report_p == report_a == controllers.Report()


@pytest.mark.slow  # two compiles of the dual-stage controller's period
def test_formation_only_is_the_dual_stage_controller_with_edge_tracking_in_the_escort(paper_params):
    config = Config(controller="formation_only")
    obs = observation((0.3, -0.2), [[0.3, 1.2], [-1.0, -0.9], [1.4, -0.9]], x_T=(20.0, 20.0), m=2)
    dual = jax.jit(dual_stage.act, static_argnums=4)
    mine = jax.jit(controllers.get("formation_only").act, static_argnums=4)
    own = {"gain": jnp.float32(2.0), "standoff": jnp.float32(0.1)}
    params = paper_params._replace(ctrl=own)
    start = dual_stage.init(None, obs, params, config)
    for stage in (CAPTURE, ESCORT):
        cs = start._replace(stage=jnp.int32(stage), esc_steps=jnp.int32(3 * stage))
        u_ref, cs_ref, report = dual(None, obs, cs, params, config)
        u, cs_new, report_new = mine(None, obs, cs, params, config)
        # The game layer is not run: its memory stays as it was; the rest is the dual-stage period's.
        games = ("ellD_prev", "g_prev", "f_prev")
        jax.tree.map(np.testing.assert_array_equal, (cs_new, report_new),
                     (cs_ref._replace(**{f: getattr(cs, f) for f in games}), report))
        if stage == CAPTURE:  # the capture stage is the dual-stage controller's, bit for bit
            np.testing.assert_array_equal(u, u_ref)
        else:
            assert bool(report.escorting)
            expected = baselines.edge_point_tracking(
                obs.x_A, obs.x_D, report.set_centre + report.set_offsets, report.guards,
                report.set_velocity, params.V_D, 2.0, 0.1)
            close(u, expected)
            assert not np.allclose(np.asarray(u), np.asarray(u_ref))  # not the game layer's command


def test_pooling_keeps_breach_not_applicable():
    """A cells table's breach_rate is NaN for a controller without a set; pooled, it stays NaN
    (never 0) wherever such a cell is in the pool, and pools as a count elsewhere."""
    cells = pd.DataFrame({
        "controller": ["dual_stage", "dual_stage", "arc_drive", "arc_drive"], "V_A": [0.9, 1.2, 0.9, 1.2],
        "n": [100, 300, 100, 300], "successes": [90, 270, 100, 300],
        "success_rate": [0.9, 0.9, 1.0, 1.0], "breach_rate": [0.1, 0.0, np.nan, np.nan],
        "timeout_rate": [0.0, 0.1, 0.0, 0.0]})
    by_controller = stats.aggregate_cells(cells, ["controller"]).set_index("controller")
    assert by_controller.loc["dual_stage", "breach_rate"] == pytest.approx(10 / 400)
    assert np.isnan(by_controller.loc["arc_drive", "breach_rate"])
    assert by_controller.loc["arc_drive", "timeout_rate"] == 0.0
    by_speed = stats.aggregate_cells(cells, ["V_A"]).set_index("V_A")
    assert np.isnan(by_speed["breach_rate"]).all()
    assert by_speed.loc[1.2, "timeout_rate"] == pytest.approx(30 / 600)


def test_outcome_table_takes_a_controller_parameter_axis():
    cells = pd.DataFrame({"arc_drive.radius": [0.3, 0.4], "n": [10, 10], "successes": [9, 10],
                          "success_rate": [0.9, 1.0], "collision_rate": [0.1, 0.0]})
    lines = stats.outcome_table(cells, ["arc_drive.radius"]).splitlines()
    assert lines[0].startswith("| arc_drive.radius | n | success")
    assert lines[2].startswith("| 0.3 | 10 | 0.900 [") and lines[2].endswith("| 0.100 |")
