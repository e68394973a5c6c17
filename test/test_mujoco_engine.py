"""The MuJoCo engine against the robot model, pinocchio and the paper engine.

Model checks (both robot presets): total mass, link masses, CoMs and sagittal
inertias equal the RobotModel's (1e-12); with the stance tip pinned, MuJoCo's
joint-space mass matrix (``mj_fullM``) and gravity force map through the velocity
map theta' -> qvel onto the paper's D(theta) and G(theta) (1e-9), and the 7x7
matrix equals pinocchio's CRBA on the checked-in URDF (free-flyer, 1e-9).

Walk comparison (paper gait, 6 steps, the planned setpoints at 500 Hz, same
controller and gains, 2 kHz in both engines; measured values in brackets):

* no fall and no slip in either engine;
* hip/knee joint trajectories, max over the walk |q_mujoco - q_paper| < 2e-3 rad
  [6.6e-4; against the plan: paper 1.6e-4, MuJoCo 6.1e-4]. Each engine tracks
  the plan to < 1e-3 rad (test_simulator's bound); what differs is MuJoCo's soft
  contact (the tips sink ~0.05 mm and the impact is spread over the 5 ms contact
  time constant instead of the instantaneous (A3)) and its first-order
  integrator; both are small against the 1e-3 rad tracking budget;
* touchdown times per step within 2 ms of each other [MuJoCo 0.18 ms earlier]:
  the plan lands tangentially, so the tip's vertical speed at landing is small
  and a height difference of ~0.05 mm (penetration, tracking) shifts contact by a
  fraction of a ms; the 1 N force threshold adds < 1 step (0.5 ms);
* touchdown positions within 1 mm per step and 6 mm after 6 steps [0.68 mm per
  step, 3.8 mm after 6]: the 1 mm tip sphere rolls forward by r dtheta_shank
  (~0.6 rad of shank rotation per stance) and the soft friction cone creeps; the
  joint angles do not see it (the world x of the walk is not compared);
* CoP in double support, relative to the rear tip, at ticks where both engines are
  in double support: within 10 mm overall [6 mm, in the first 20 ms after
  touchdown, the impact transient of the soft contact] and within 1 mm from 30 ms
  after touchdown to the last tick before the planned end of DS [0.5 mm] (at the
  end tick the paper engine releases the rear tip at once, MuJoCo over ~1.5 ms
  of unloading [1.3 mm]); the DS stability margin (CoP inside the support
  segment) > 0.1 m in both [0.161 m paper, 0.162 m MuJoCo];
* max penetration < 1 mm [0.04 mm].

Both presets (MuJoCo alone, 6 steps): no fall, no slip, 6 touchdowns, hip/knee
tracking of the plan < 2e-3 rad [paper 6.1e-4, RABBIT 2.5e-4]. The RABBIT preset
is not compared tick by tick with the paper engine: late in its double support
the rear tip carries ~150 N at sub-micron penetration, and MuJoCo's contact drops
out for one 0.5 ms step (dist crosses 0) before reloading - a CoP spike of one
tick (the 2 ms liftoff debounce keeps the events and the controller's mode clean).
"""

import numpy as np
import pytest

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.joints import SupportLeg
from biped_gait.model.kinematics import points, unit_derivative
from biped_gait.model.robot import load_robot, urdf_file
from biped_gait.sim.setpoint_sources import SetpointTrack
from biped_gait.sim.sim_types import ContactMode, EventKind
from biped_gait.sim.simulator import HybridSimulator

mujoco = pytest.importorskip('mujoco')

from biped_gait.sim.mujoco_engine import MujocoSimulator  # noqa: E402, I100
from biped_gait.sim.mujoco_model import build_model, MJ_JOINTS  # noqa: E402

RATE = 500.0
STEPS = 6


def _state(robot, theta, dtheta=None):
    """Return qpos for absolute angles (left stance, tip at the origin) and T: theta' -> qvel."""
    hip = points(theta, robot)['hip']
    qpos = np.array([hip[0], hip[1], theta[2], theta[1] - theta[2], theta[0] - theta[1],
                     theta[3] - theta[2], theta[4] - theta[3]])
    t = np.zeros((7, 5))
    t[:2, :2] = np.stack([robot.shank * unit_derivative(theta[0]),
                          robot.thigh * unit_derivative(theta[1])], -1)
    t[2, 2] = 1.0
    t[3, [1, 2]] = 1.0, -1.0
    t[4, [0, 1]] = 1.0, -1.0
    t[5, [3, 2]] = 1.0, -1.0
    t[6, [4, 3]] = 1.0, -1.0
    return qpos, t


def _mass_matrix(model, data, qpos):
    data.qpos[:] = qpos
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, m)
    return m


def test_model_masses_and_inertias_are_the_robot_model(robot):
    """Total mass, per-link mass, CoM offset and sagittal inertia are the RobotModel's."""
    model = build_model(robot)
    assert [model.joint(i).name for i in range(model.njnt)] == list(MJ_JOINTS)
    assert mujoco.mj_getTotalmass(model) == pytest.approx(robot.total_mass, abs=1e-12)
    for name, link, z in (('torso', 2, robot.com[2]),
                          ('left_thigh', 1, -(robot.length[1] - robot.com[1])),
                          ('right_thigh', 3, -(robot.length[3] - robot.com[3])),
                          ('left_shank', 0, -(robot.length[0] - robot.com[0])),
                          ('right_shank', 4, -(robot.length[4] - robot.com[4]))):
        body = model.body(name)
        assert body.mass[0] == pytest.approx(robot.mass[link], abs=1e-12)
        np.testing.assert_allclose(body.inertia, robot.inertia[link], atol=1e-12)
        np.testing.assert_allclose(body.ipos, [0.0, 0.0, z], atol=1e-12)


@pytest.mark.parametrize('seed', range(3))
def test_mass_matrix_and_gravity_match_the_paper_model(robot, seed):
    """T^T M_mujoco T = D(theta), T^T qfrc_bias = G(theta); tips where the paper puts them."""
    model = build_model(robot)
    data = mujoco.MjData(model)
    theta = np.random.default_rng(seed).uniform(-0.8, 0.8, 5)
    qpos, t = _state(robot, theta)
    m = _mass_matrix(model, data, qpos)
    dyn = Dynamics(robot)
    assert np.max(np.abs(t.T @ m @ t - dyn.mass_matrix(theta))) < 1e-9
    assert np.max(np.abs(t.T @ data.qfrc_bias - dyn.gravity(theta))) < 1e-9
    pts = points(theta, robot)
    np.testing.assert_allclose(data.site('left_tip').xpos[[0, 2]], pts['stance_tip'],
                               atol=1e-12)
    np.testing.assert_allclose(data.site('right_tip').xpos[[0, 2]], pts['swing_tip'],
                               atol=1e-12)


@pytest.mark.parametrize('seed', range(3))
def test_mass_matrix_matches_pinocchio(robot, seed):
    """The MuJoCo 7x7 M equals pinocchio's CRBA on the URDF (free-flyer, massless feet)."""
    pin = pytest.importorskip('pinocchio')
    pmodel = pin.buildModelFromUrdf(str(urdf_file(robot)), pin.JointModelFreeFlyer())
    model = build_model(robot)
    theta = np.random.default_rng(20 + seed).uniform(-0.8, 0.8, 5)
    qpos, _ = _state(robot, theta)
    m = _mass_matrix(model, mujoco.MjData(model), qpos)
    q = pin.neutral(pmodel)
    q[0], q[2] = qpos[0], qpos[1]
    q[3:7] = [0.0, np.sin(qpos[2] / 2), 0.0, np.cos(qpos[2] / 2)]
    vmap = np.zeros((pmodel.nv, 7))                 # qvel (mujoco) -> v (pinocchio)
    c, s = np.cos(qpos[2]), np.sin(qpos[2])
    vmap[np.ix_([0, 2], [0, 1])] = [[c, -s], [s, c]]   # world (x, z) -> base frame
    vmap[4, 2] = 1.0
    for col, name in enumerate(MJ_JOINTS[3:], start=3):
        joint = pmodel.joints[pmodel.getJointId(name)]
        q[joint.idx_q] = qpos[col]
        vmap[joint.idx_v, col] = 1.0
    mp = pin.crba(pmodel, pmodel.createData(), q)
    mp = np.triu(mp) + np.triu(mp, 1).T
    assert np.max(np.abs(vmap.T @ mp @ vmap - m)) < 1e-9


@pytest.fixture(scope='module')
def walks():
    """Both engines walking 6 steps of the paper's default gait's setpoints at 500 Hz."""
    gait = synthesize(default_parameters(), load_robot('paper')).gait
    track = SetpointTrack.from_gait(gait, STEPS * gait.step_duration + 0.2, rate=RATE)
    out = {}
    for name, cls in (('paper', HybridSimulator), ('mujoco', MujocoSimulator)):
        sim = cls(gait.robot)
        sim.reset_from_setpoint(track(0.0))
        events, ticks = [], []
        while sim.time < STEPS * gait.step_duration - 1e-9 and not sim.fallen:
            events += sim.advance(track, 1.0 / RATE)
            ticks.append(sim.snapshot())
        out[name] = {'sim': sim, 'events': events, 'ticks': ticks}
    return gait, out


def test_both_engines_walk_without_falling_or_slipping(walks):
    """Six touchdowns each, no fall, no slip, sub-mm penetration in MuJoCo."""
    _, out = walks
    for run in out.values():
        kinds = [e.kind for e in run['events']]
        assert not run['sim'].fallen
        assert EventKind.FALL not in kinds and EventKind.SLIP not in kinds
        assert kinds.count(EventKind.TOUCHDOWN) == STEPS
    assert out['mujoco']['sim'].max_penetration < 1e-3


def test_joint_trajectories_agree(walks):
    """Max |q_mujoco - q_paper| over hips and knees < 2e-3 rad at every tick."""
    _, out = walks
    a, b = out['paper']['ticks'], out['mujoco']['ticks']
    assert len(a) == len(b)
    np.testing.assert_allclose([s.time for s in a], [s.time for s in b], atol=1e-9)
    diff = np.array([np.abs(x.positions - y.positions)[[0, 1, 3, 4]] for x, y in zip(a, b)])
    assert np.max(diff) < 2e-3, np.max(diff)


def test_touchdown_times_and_places_agree(walks):
    """Per step: touchdown times within 2 ms, places within 1 mm per step."""
    gait, out = walks
    td = {k: [e for e in run['events'] if e.kind == EventKind.TOUCHDOWN]
          for k, run in out.items()}
    times = {k: np.array([e.time for e in v]) for k, v in td.items()}
    assert np.max(np.abs(times['mujoco'] - times['paper'])) < 2e-3
    assert [e.tip for e in td['mujoco']] == [e.tip for e in td['paper']]
    xs = {k: np.array([e.values['x'] for e in v]) for k, v in td.items()}
    drift = xs['mujoco'] - xs['paper']
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], drift])))) < 1e-3
    assert np.max(np.abs(drift)) < STEPS * 1e-3


def test_double_support_cop_agrees(walks):
    """DS centre of pressure (from the rear tip) within 10 mm, 1 mm after the impact transient."""
    gait, out = walks
    td = [e.time for e in out['paper']['events'] if e.kind == EventKind.TOUCHDOWN]
    diffs, settled, margins = [], [], []
    for x, y in zip(out['paper']['ticks'], out['mujoco']['ticks']):
        if x.mode != ContactMode.DOUBLE or y.mode != ContactMode.DOUBLE:
            continue
        rel = []
        for s in (x, y):
            rear, front = sorted([s.left_tip[0], s.right_tip[0]])
            rel.append(s.cop - rear)
            margins.append(min(s.cop - rear, front - s.cop))
        diffs.append(abs(rel[1] - rel[0]))
        since = x.time - max(t for t in td if t <= x.time + 1e-9)
        if 0.03 <= since < gait.parameters.double_support_duration - 1e-3:
            settled.append(diffs[-1])
    assert len(settled) > STEPS * 10
    assert max(diffs) < 1e-2, max(diffs)
    assert max(settled) < 1e-3, max(settled)
    assert min(margins) > 0.1


def test_reset_from_setpoint_and_joint_state(walks):
    """The reset infers the contact like the paper engine; joint_state in JOINT_NAMES order."""
    gait, _ = walks
    track = SetpointTrack.from_gait(gait, 2.0, rate=RATE)
    sim = MujocoSimulator(gait.robot)
    for t, stance, mode in ((0.3, SupportLeg.LEFT, ContactMode.SINGLE),
                            (1.0, SupportLeg.RIGHT, ContactMode.SINGLE),
                            (0.65, SupportLeg.LEFT, ContactMode.DOUBLE)):
        sim.reset_from_setpoint(track(t), time=t, x=0.5)
        assert (sim.stance, sim.mode) == (stance, mode)
        assert sim.time == pytest.approx(t)
        theta, _ = sim.absolute_angles(stance)
        np.testing.assert_allclose(theta, gait.sample([t]).theta[0], atol=1e-9)
        q, _, _ = sim.joint_state()
        np.testing.assert_allclose(q[[0, 1, 3, 4]], track(t).positions[[0, 1, 3, 4]],
                                   atol=1e-9)
        tips = sim.snapshot()
        front = max(tips.left_tip[0], tips.right_tip[0])
        assert (tips.left_tip if stance == SupportLeg.LEFT else tips.right_tip)[1] == \
            pytest.approx(0.0, abs=1e-12)
        if mode == ContactMode.DOUBLE:
            assert front == pytest.approx(0.5, abs=1e-12)


def test_fall_freezes_and_time_advances(walks):
    """Zero torque: the robot falls (a FALL event), then the posture is frozen."""
    gait, _ = walks
    track = SetpointTrack.from_gait(gait, 2.0, rate=RATE)
    sim = MujocoSimulator(gait.robot)
    sim.reset_from_setpoint(track(0.3), time=0.3)
    events = []
    while not sim.fallen and sim.time < 3.0:
        events += sim.advance(track, 1.0 / RATE, torque=np.zeros(6))
    assert sim.fallen and events[-1].kind == EventKind.FALL
    frozen = sim.snapshot()
    sim.advance(track, 0.1)
    np.testing.assert_array_equal(sim.snapshot().positions, frozen.positions)
    assert sim.time == pytest.approx(frozen.time + 0.1)


def test_mujoco_walks_the_default_gait(robot):
    """Each preset: 6 steps, no fall or slip, the plan tracked within 2e-3 rad."""
    gait = synthesize(default_parameters(), robot).gait
    track = SetpointTrack.from_gait(gait, STEPS * gait.step_duration + 0.2, rate=RATE)
    sim = MujocoSimulator(robot)
    sim.reset_from_setpoint(track(0.0))
    events, error = [], 0.0
    while sim.time < STEPS * gait.step_duration - 1e-9 and not sim.fallen:
        events += sim.advance(track, 1.0 / RATE)
        q, _, _ = sim.joint_state()
        error = max(error, float(np.max(np.abs(q - track(sim.time).positions)[[0, 1, 3, 4]])))
    kinds = [e.kind for e in events]
    assert not sim.fallen and EventKind.SLIP not in kinds
    assert kinds.count(EventKind.TOUCHDOWN) == STEPS
    assert error < 2e-3, error
