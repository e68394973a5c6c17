"""Analysis of a recorded walk: read the bag back, compare the simulation with the plan.

Reads the MCAP file of a rosbag2 directory with the ``mcap`` reader and the ROS 2
decoder of ``mcap-ros2-support`` (schemas from the bag itself, no rclpy), and
computes the summary of the main job: tracking error, touchdown timing against
the plan, impact velocity jumps, ZMP against the support region, friction ratio,
torques, message counts. World frame of the bag: ROS x forward, z up (the
paper's y). Times in seconds from the first setpoint.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from biped_gait.analysis.figures import pyplot
from biped_gait.gait import report_payload
from biped_gait.model.joints import absolute_angles, JOINT_NAMES, SupportLeg
from biped_gait.model.kinematics import points
from biped_gait.model.robot import RobotModel

TOPICS = {
    'plan': '/joint_trajectory', 'sim': '/joint_states', 'tracking': '/biped_sim/tracking',
    'zmp_sim': '/biped_sim/zmp', 'zmp_plan': '/gait_server/zmp',
    'grf_left': '/biped_sim/ground_reaction/left', 'grf_right': '/biped_sim/ground_reaction/right',
    'base': '/biped_sim/base_pose', 'events': '/biped_sim/events',
    'report': '/gait_server/report',
}


def _stamp(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


@dataclass
class WalkRecord:
    """Time series of one recorded walk (arrays; times [s] of ROS time)."""

    plan_t: np.ndarray
    plan_q: np.ndarray
    plan_effort: np.ndarray
    sim_t: np.ndarray
    sim_q: np.ndarray
    sim_effort: np.ndarray
    tracking_t: np.ndarray
    tracking_q: np.ndarray
    zmp_t: np.ndarray
    zmp_x: np.ndarray
    zmp_plan_t: np.ndarray
    zmp_plan_x: np.ndarray
    grf_t: np.ndarray
    grf_left: np.ndarray
    grf_right: np.ndarray
    base_t: np.ndarray
    base: np.ndarray
    events: List[Dict[str, str]]
    recorder: Dict[str, str]
    counts: Dict[str, int]
    report: Dict[str, object]


def find_mcaps(bag: Union[str, Path]) -> List[Path]:
    """The .mcap files of a rosbag2 directory in recording order (or the file itself)."""
    bag = Path(bag)
    if bag.is_file():
        return [bag]

    def order(path: Path) -> Tuple[int, str]:
        suffix = path.stem.rsplit('_', 1)[-1]
        return (int(suffix) if suffix.isdigit() else -1, path.name)
    files = sorted(bag.glob('*.mcap'), key=order)
    if not files:
        raise FileNotFoundError(f'no .mcap file in {bag}')
    return files


def find_mcap(bag: Union[str, Path]) -> Path:
    """The first .mcap file of a rosbag2 directory (or the file itself)."""
    return find_mcaps(bag)[0]


def read_walk(bag: Union[str, Path]) -> WalkRecord:
    """Decode the topics of :data:`TOPICS` from the bag."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    series: Dict[str, list] = {k: [] for k in TOPICS}
    counts: Dict[str, int] = {}
    wanted = {v: k for k, v in TOPICS.items()}
    metadata: Dict[str, Dict[str, str]] = {}
    for path in find_mcaps(bag):                     # a split bag: every file in order
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None:
                by_id = summary.statistics.channel_message_counts
                for cid, n in by_id.items():
                    topic = summary.channels[cid].topic
                    counts[topic] = counts.get(topic, 0) + n
            for _, channel, _, msg in reader.iter_decoded_messages(topics=list(wanted)):
                series[wanted[channel.topic]].append(msg)
            metadata.update({m.name: dict(m.metadata) for m in reader.iter_metadata()})
    plan = series['plan']
    sim = series['sim']
    order = [list(sim[0].name).index(n) for n in JOINT_NAMES] if sim else list(range(6))
    plan_order = ([list(plan[0].joint_names).index(n) for n in JOINT_NAMES] if plan
                  else list(range(6)))

    def arr(rows, width=None):
        values = np.array(rows, dtype=float)
        return values.reshape(-1, width) if width else values
    events = [{kv.key: kv.value for kv in s.values} | {'name': s.name, 'message': s.message}
              for m in series['events'] for s in m.status]
    recorder = metadata.get('recorder_stats', {})
    report = (report_payload.decode(kv for s in series['report'][-1].status for kv in s.values)
              if series['report'] else {})
    grf = series['grf_left']
    return WalkRecord(
        plan_t=arr([_stamp(m.header) for m in plan]),
        plan_q=arr([[m.points[0].positions[i] for i in plan_order] for m in plan], 6),
        plan_effort=arr([[m.points[0].effort[i] if len(m.points[0].effort) else np.nan
                          for i in plan_order] for m in plan], 6),
        sim_t=arr([_stamp(m.header) for m in sim]),
        sim_q=arr([[m.position[i] for i in order] for m in sim], 6),
        sim_effort=arr([[m.effort[i] for i in order] for m in sim], 6),
        tracking_t=arr([_stamp(m.header) for m in series['tracking']]),
        tracking_q=arr([[m.position[i] for i in order] for m in series['tracking']], 6),
        zmp_t=arr([_stamp(m.header) for m in series['zmp_sim']]),
        zmp_x=arr([m.point.x for m in series['zmp_sim']]),
        zmp_plan_t=arr([_stamp(m.header) for m in series['zmp_plan']]),
        zmp_plan_x=arr([m.point.x for m in series['zmp_plan']]),
        grf_t=arr([_stamp(m.header) for m in grf]),
        grf_left=arr([[m.wrench.force.x, m.wrench.force.z] for m in grf], 2),
        grf_right=arr([[m.wrench.force.x, m.wrench.force.z] for m in series['grf_right']], 2),
        base_t=arr([_stamp(m.header) for m in series['base']]),
        base=arr([[m.pose.position.x, m.pose.position.z,
                   2 * np.arctan2(m.pose.orientation.y, m.pose.orientation.w)]
                  for m in series['base']], 3),
        events=events, recorder=recorder, counts=counts, report=report)


#: Time series of a WalkRecord: time field -> the fields sampled at those times.
_SERIES = {'plan_t': ('plan_q', 'plan_effort'), 'sim_t': ('sim_q', 'sim_effort'),
           'tracking_t': ('tracking_q',), 'zmp_t': ('zmp_x',), 'zmp_plan_t': ('zmp_plan_x',),
           'grf_t': ('grf_left', 'grf_right'), 'base_t': ('base',)}


def crop(record: WalkRecord, end: float) -> WalkRecord:
    """The part of a walk up to ROS time ``end`` [s] (series, events by their stamp).

    Message counts and recorder statistics stay those of the whole bag.
    """
    out = dict(vars(record))
    for time_field, fields in _SERIES.items():
        keep = getattr(record, time_field) <= end
        for name in (time_field, *fields):
            out[name] = getattr(record, name)[keep]
    out['events'] = [e for e in record.events
                     if 'stamp_ns' not in e or int(e['stamp_ns']) * 1e-9 <= end]
    return WalkRecord(**out)


def tip_positions(base: np.ndarray, q: np.ndarray,
                  robot: RobotModel) -> Tuple[np.ndarray, np.ndarray]:
    """World (x, z) of the left and right tips from base (x, z, pitch) and joints (N, 6).

    :func:`~biped_gait.model.kinematics.points` anchored at the hip (the base), with the
    left leg labelled as the stance leg (the labelling does not move a tip).
    """
    theta = absolute_angles(q, base[:, 2], SupportLeg.LEFT)
    p = points(theta, robot, base[:, :2], anchor='hip')
    return p['stance_tip'], p['swing_tip']


def planned_touchdowns(t: np.ndarray, q: np.ndarray, robot: RobotModel) -> np.ndarray:
    """Touchdown times [s] of the planned stream (setpoints at times t, joints (N, 6)).

    The planned swing-tip height h above the stance tip (FK of the setpoint, torso
    upright) lands tangentially, h = c (t_td - t)^2 (1 + O(t_td - t)), so sqrt(h) is
    fitted with a quadratic over the last samples of each swing (the quadratic term
    takes the next order: a straight line is biased by ~0.06 ms at 2 ms samples) and
    its zero next to the last sample is the touchdown time.
    """
    zero = np.zeros((len(t), 3))
    left, right = tip_positions(zero, q, robot)
    h = np.abs(left[:, 1] - right[:, 1])
    airborne = h > 1e-7
    ends = np.flatnonzero(airborne[:-1] & ~airborne[1:])
    times = []
    for end in ends:
        idx = np.arange(max(end - 5, 0), end + 1)
        idx = idx[airborne[idx] & (h[idx] < 4e-3)]
        if len(idx) < 4:
            continue
        roots = np.roots(np.polyfit(t[idx] - t[end], np.sqrt(h[idx]), 2))
        roots = roots[np.isreal(roots)].real
        if len(roots):
            times.append(t[end] + roots[np.argmin(np.abs(roots))])
    return np.array(times)


def summarize(record: WalkRecord, robot: RobotModel, mu: float) -> Dict[str, object]:
    """The numbers of the main job's summary (see the README)."""
    ev = record.events
    touchdowns = [e for e in ev if e.get('kind') == 'touchdown']
    falls = [e for e in ev if e.get('kind') == 'fall']
    sim_td = np.array([int(e['stamp_ns']) * 1e-9 for e in touchdowns if 'stamp_ns' in e])
    plan_td = planned_touchdowns(record.plan_t, record.plan_q, robot)
    errors = np.array([np.min(np.abs(plan_td - s)) for s in sim_td]) if len(plan_td) else []
    jumps = [float(e[k]) for e in touchdowns for k in e if k.startswith('velocity_jump.')]
    rms = np.sqrt(np.mean(record.tracking_q ** 2, axis=0)) if len(record.tracking_q) else []
    contact_l, contact_r = record.grf_left[:, 1] > 1.0, record.grf_right[:, 1] > 1.0
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.concatenate([
            np.abs(record.grf_left[contact_l, 0] / record.grf_left[contact_l, 1]),
            np.abs(record.grf_right[contact_r, 0] / record.grf_right[contact_r, 1])])
    margin = double_support_zmp_margin(record, robot)
    speed = float('nan')          # hip advance between the first and the last touchdown
    if len(sim_td) > 1 and len(record.base_t) > 1:
        x = np.interp(sim_td[[0, -1]], record.base_t, record.base[:, 0])
        speed = float((x[1] - x[0]) / (sim_td[-1] - sim_td[0]))
    peak = np.nanmax(np.abs(record.sim_effort), axis=0) if len(record.sim_effort) else []
    return {
        'steps': len(touchdowns), 'falls': len(falls),
        'touchdown_timing_error_max_ms': float(np.max(errors) * 1e3) if len(errors) else None,
        'touchdown_timing_error_mean_ms': float(np.mean(errors) * 1e3) if len(errors) else None,
        'impact_velocity_jump_max': float(np.max(np.abs(jumps))) if jumps else 0.0,
        'tracking_rms_rad': {n: float(v) for n, v in zip(JOINT_NAMES, rms)},
        'tracking_rms_max_rad': float(np.max(rms)) if len(rms) else None,
        'max_friction_ratio': float(np.max(ratio)) if len(ratio) else None,
        'friction_coefficient': mu,
        'ds_zmp_margin_min_m': margin,
        'mean_speed_sim': speed,
        'peak_torques_sim': {n: float(v) for n, v in zip(JOINT_NAMES, peak)},
        'messages_per_topic': dict(sorted(record.counts.items())),
        'messages_recorded': int(sum(record.counts.values())),
        'recorder': record.recorder,
    }


def double_support_zmp_margin(record: WalkRecord, robot: RobotModel) -> Optional[float]:
    """Min over simulated double support of the ZMP distance to the nearer tip [m]."""
    if not (len(record.zmp_t) and len(record.grf_t) and len(record.base_t)):
        return None
    q = _at(record.zmp_t, record.sim_t, record.sim_q)
    base = _at(record.zmp_t, record.base_t, record.base)
    fl = _at(record.zmp_t, record.grf_t, record.grf_left)
    fr = _at(record.zmp_t, record.grf_t, record.grf_right)
    left, right = tip_positions(base, q, robot)
    double = (fl[:, 1] > 1.0) & (fr[:, 1] > 1.0)
    if not np.any(double):
        return None
    lo = np.minimum(left[double, 0], right[double, 0])
    hi = np.maximum(left[double, 0], right[double, 0])
    z = record.zmp_x[double]
    return float(np.min(np.minimum(z - lo, hi - z)))


def _at(t: np.ndarray, ts: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values of a series (ts, values (N, k)) at times t (nearest earlier sample)."""
    idx = np.clip(np.searchsorted(ts, t, side='right') - 1, 0, len(ts) - 1)
    return values[idx]


def write_walk_figures(record: WalkRecord, robot: RobotModel, mu: float,
                       out: Union[str, Path]) -> List[Path]:
    """Simulated-vs-planned figures of the whole walk (PNG): joints, torques, ZMP, GRF."""
    plt = pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = record.plan_t[0] if len(record.plan_t) else 0.0
    paths = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        paths.append(out / name)

    def joint_grid(planned: np.ndarray, simulated: np.ndarray, unit: str, name: str) -> None:
        fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
        for j, joint in enumerate(JOINT_NAMES):
            ax = axes[j % 3, j // 3]
            ax.plot(record.plan_t - t0, planned[:, j], label='planned')
            ax.plot(record.sim_t - t0, simulated[:, j], '--', label='simulated')
            ax.set(title=joint, ylabel=unit)
        axes[-1, 0].set_xlabel('t [s]')
        axes[-1, 1].set_xlabel('t [s]')
        axes[0, 0].legend()
        save(fig, name)

    joint_grid(record.plan_q, record.sim_q, '[rad]', 'walk_joint_angles.png')
    joint_grid(record.plan_effort, record.sim_effort, '[N m]', 'walk_torques.png')

    fig, ax = plt.subplots(figsize=(12, 4))
    if len(record.base_t) and len(record.sim_t):
        q = _at(record.base_t, record.sim_t, record.sim_q)
        left, right = tip_positions(record.base, q, robot)
        fl = _at(record.base_t, record.grf_t, record.grf_left) if len(record.grf_t) else None
        fr = _at(record.base_t, record.grf_t, record.grf_right) if len(record.grf_t) else None
        if fl is not None:
            inf = np.inf
            lo = np.minimum(np.where(fl[:, 1] > 1, left[:, 0], inf),
                            np.where(fr[:, 1] > 1, right[:, 0], inf))
            hi = np.maximum(np.where(fl[:, 1] > 1, left[:, 0], -inf),
                            np.where(fr[:, 1] > 1, right[:, 0], -inf))
            ok = np.isfinite(lo) & np.isfinite(hi)
            ax.fill_between(record.base_t - t0, np.where(ok, lo, np.nan),
                            np.where(ok, hi, np.nan), color='0.85', label='support region')
        ax.plot(record.base_t - t0, left[:, 0], lw=0.8, label='left tip')
        ax.plot(record.base_t - t0, right[:, 0], lw=0.8, label='right tip')
    ax.plot(record.zmp_plan_t - t0, record.zmp_plan_x, label='ZMP planned')
    ax.plot(record.zmp_t - t0, record.zmp_x, '--', label='ZMP simulated (CoP)')
    ax.set(xlabel='t [s]', ylabel='x [m]', title='ZMP and support region over the walk')
    ax.legend(ncol=3, fontsize='small')
    save(fig, 'walk_zmp_support.png')

    fig, (ax_f, ax_r) = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for name, f in (('left', record.grf_left), ('right', record.grf_right)):
        ax_f.plot(record.grf_t - t0, f[:, 1], label=f'{name} F_normal')
        ax_f.plot(record.grf_t - t0, f[:, 0], label=f'{name} F_x')
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.where(f[:, 1] > 1.0, np.abs(f[:, 0] / f[:, 1]), np.nan)
        ax_r.plot(record.grf_t - t0, ratio, label=f'{name} |F_x/F_normal|')
    ax_r.axhline(mu, color='r', ls=':', label='mu')
    ax_f.set(ylabel='[N]', title='Simulated ground reaction forces')
    ax_r.set(xlabel='t [s]', ylabel='[-]', title='Friction ratio')
    ax_f.legend(ncol=4, fontsize='small')
    ax_r.legend(fontsize='small')
    save(fig, 'walk_grf_friction.png')
    return paths
