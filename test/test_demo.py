"""The main job end to end, as ``make demo`` runs it, and its bag in independent readers.

Short demo runs (real gait_server and biped_sim processes over DDS, own domain, on
simulated time) are shared by the tests of this module: one as fast as the host
allows and one at real time. The walk is a function of the gait alone, so both
give the same figures; the figures are recomputed from the bag with the ``rosbags``
and ``mcap`` readers, independently of the demo's own analysis. The failure exits
of the README (an infeasible gait, a fall, a node killed mid-walk) are exercised.
Waits are generous: a slow host only takes longer.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Dict, List
import xml.etree.ElementTree as ET

import numpy as np
import pytest

STEPS = 3
#: Wall-clock bound [s] of one demo run.
RUN_TIMEOUT = 600
#: Summary figures that are physics (a function of the gait alone).
PHYSICS = ('steps', 'falls', 'ds_zmp_margin_min_m', 'impact_velocity_jump_max',
           'touchdown_timing_error_max_ms', 'touchdown_timing_error_mean_ms',
           'tracking_rms_max_rad', 'max_friction_ratio', 'mean_speed_sim', 'analysed_until_s')

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _env(offset: int) -> Dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(150 + (os.getpid() + offset) % 50),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')


def _demo(out: Path, offset: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-m', 'biped_gait.ros.demo', '--out', str(out),
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=_env(offset), start_new_session=True)


def _run(out: Path, offset: int, *args: str) -> subprocess.CompletedProcess:
    proc = _demo(out, offset, *args)
    try:
        stdout, stderr = proc.communicate(timeout=RUN_TIMEOUT)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _only_run(out: Path) -> Path:
    dirs = list(out.iterdir())
    assert len(dirs) == 1, dirs
    return dirs[0]


@pytest.fixture(scope='module')
def run_dir(tmp_path_factory) -> Path:
    """A finished demo run directory (real-time factor 0: as fast as possible)."""
    out = tmp_path_factory.mktemp('runs')
    proc = _run(out, 0, '--steps', str(STEPS), '--real-time-factor', '0')
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return _only_run(out)


@pytest.fixture(scope='module')
def summary(run_dir) -> Dict:
    """The run's summary.json."""
    return json.loads((run_dir / 'summary.json').read_text())


@pytest.fixture(scope='module')
def bag(run_dir) -> Dict[str, List]:
    """Every message of the bag, decoded by rosbags: topic -> [(log time, message)]."""
    from rosbags.highlevel import AnyReader
    out: Dict[str, List] = {}
    with AnyReader([run_dir / 'bag']) as reader:
        for connection, log_time, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (log_time, reader.deserialize(raw, connection.msgtype)))
    return out


def _gait_parameters(run_dir: Path) -> Dict[str, float]:
    from mcap.reader import make_reader
    with open(next((run_dir / 'bag').glob('*.mcap')), 'rb') as f:
        metadata = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    return {k: float(v) for k, v in metadata['gait_parameters'].items() if v != 'auto'}


def _events(bag: Dict[str, List], kind: str) -> List[Dict[str, str]]:
    return [{kv.key: kv.value for kv in s.values} for _, m in bag['/biped_sim/events']
            for s in m.status if any(kv.key == 'kind' and kv.value == kind for kv in s.values)]


def test_walked_without_falling_or_dropping(summary):
    """The demo walked the steps asked, did not fall and the recorder dropped nothing."""
    assert summary['steps'] == STEPS and summary['falls'] == 0
    assert summary['recorder']['dropped'] == '0' and not summary['failures']


def test_touchdowns_and_footholds_from_the_bag(run_dir, bag, summary):
    """From the bag alone: touchdowns at T_S + k (T_S + T_D), footholds S_L / 2 apart."""
    p = _gait_parameters(run_dir)
    touchdowns = _events(bag, 'touchdown')[:STEPS]
    times = np.array([int(e['stamp_ns']) * 1e-9 for e in touchdowns])
    t_s, t_d = p['single_support_duration'], p['double_support_duration']
    # The stream's tick 0 (the first /joint_trajectory stamp) is the start of a step.
    first = bag['/joint_trajectory'][0][1].header.stamp
    t0 = first.sec + 1e-9 * first.nanosec
    planned = t0 + t_s + np.arange(STEPS) * (t_s + t_d)
    errors = np.abs(times - planned)
    assert np.all(errors < 5e-3), errors
    assert summary['touchdown_timing_error_max_ms'] == pytest.approx(errors.max() * 1e3,
                                                                     abs=0.05)
    x = np.array([float(e['x']) for e in touchdowns])
    np.testing.assert_allclose(np.diff(x), p['step_length'] / 2, atol=1e-3)


def test_double_support_zmp_margin_from_the_bag(run_dir, bag, summary):
    """From the bag alone: the simulated ZMP stays inside the feet in double support."""
    p = _gait_parameters(run_dir)
    touchdowns = _events(bag, 'touchdown')[:STEPS]
    zmp = np.array([(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.point.x)
                    for _, m in bag['/biped_sim/zmp']])
    margins = []
    for k, event in enumerate(touchdowns):
        start = int(event['stamp_ns']) * 1e-9
        front = float(event['x'])
        rear = front - p['step_length'] / 2
        inside = (zmp[:, 0] > start + 0.01) & (zmp[:, 0] < start + p['double_support_duration'])
        assert np.count_nonzero(inside) >= 3, k
        x = zmp[inside, 1]
        margins.append(np.min(np.minimum(x - rear, front - x)))
    assert min(margins) > 0.05, margins
    assert summary['ds_zmp_margin_min_m'] > 0.0


def test_the_same_walk_at_real_time(tmp_path_factory, summary):
    """At real-time factor 1 the summary's physics figures equal the unpaced run's."""
    out = tmp_path_factory.mktemp('runs_rt')
    proc = _run(out, 1, '--steps', str(STEPS), '--real-time-factor', '1')
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    other = json.loads((_only_run(out) / 'summary.json').read_text())
    for key in PHYSICS:
        assert other[key] == pytest.approx(summary[key], abs=1e-9), key
    for joint, value in summary['peak_torques_sim'].items():
        assert other['peak_torques_sim'][joint] == pytest.approx(value, abs=1e-9), joint


def test_an_infeasible_gait_exits_1_with_the_reason(tmp_path):
    """PARAMS with an unreachable hip height: exit 1, the parameter named on stderr."""
    params = tmp_path / 'bad.yaml'
    params.write_text('gait_server:\n  ros__parameters:\n    hip_height: 1.2\n')
    proc = _run(tmp_path / 'runs', 2, '--steps', '1', '--params-file', str(params))
    assert proc.returncode == 1
    assert 'hip_height' in proc.stderr, proc.stderr


def test_a_fall_exits_1_with_the_reason(tmp_path):
    """A simulator that reports a fall at once: exit 1, 'fell' on stderr, a summary."""
    proc = _run(tmp_path / 'runs', 3, '--steps', '2', '--sim-param', 'fall_hip_height:=0.9')
    assert proc.returncode == 1, proc.stdout[-3000:]
    assert 'fell' in proc.stderr, proc.stderr
    assert (_only_run(tmp_path / 'runs') / 'summary.json').exists()


def _children(pid: int) -> List[int]:
    path = Path(f'/proc/{pid}/task/{pid}/children')
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def test_a_node_killed_mid_walk_exits_1_with_the_reason(tmp_path):
    """gait_server SIGKILLed after the first step: exit 1, 'gait_server died' on stderr."""
    proc = _demo(tmp_path / 'runs', 4, '--steps', '10')
    try:
        end = time.monotonic() + RUN_TIMEOUT
        for line in proc.stdout:
            if 'step   1/' in line or time.monotonic() > end:
                break
        server = [c for c in _children(proc.pid)
                  if 'gait_server' in Path(f'/proc/{c}/cmdline').read_text(errors='replace')]
        assert server, 'no gait_server child'
        os.kill(server[0], signal.SIGKILL)
        _, stderr = proc.communicate(timeout=RUN_TIMEOUT)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1
    assert 'gait_server died' in stderr, stderr


def test_figures_written(run_dir):
    """The paper's figures and the simulated-vs-planned ones are PNG files."""
    names = {p.name for p in (run_dir / 'figures').glob('*.png')}
    assert {'fig3a_x_t.png', 'fig5_double_support_zmp.png', 'fig6_stick_diagram.png',
            'walk_joint_angles.png', 'walk_zmp_support.png', 'walk_torques.png',
            'walk_grf_friction.png'} <= names


def _urdf_links(text):
    return {link.get('name') for link in ET.fromstring(text).findall('link')}


def test_robot_is_renderable_from_the_bag_mcap_reader(run_dir):
    """The mcap reader (ROS 2 decoder) finds /robot_description; /tf covers every link."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    mcap = next((run_dir / 'bag').glob('*.mcap'))
    description, frames = None, []
    with open(mcap, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(
                topics=['/robot_description', '/tf']):
            if channel.topic == '/robot_description':
                description = msg.data
            else:
                frames.append({t.child_frame_id: t.header.frame_id for t in msg.transforms})
    assert description is not None and frames
    links = _urdf_links(description)
    for tree in frames:
        for link in links:
            frame, hops = link, 0
            while frame in tree and hops < 20:       # walk up to the world frame
                frame, hops = tree[frame], hops + 1
            assert frame == 'odom', f'{link} not connected to odom in a /tf message'


def test_every_message_decodes_with_rosbags(bag):
    """The rosbags reader opens the bag directory and decodes every message from its schemas."""
    for topic in ('/joint_states', '/joint_trajectory', '/tf', '/clock', '/robot_description',
                  '/biped_sim/events', '/gait_server/report'):
        assert len(bag.get(topic, [])) > 0, topic


def test_log_times_are_simulated_time(bag):
    """The bag's log times are /clock's: the first frame is the robot at t = 0."""
    clock = [c.clock.sec * 10 ** 9 + c.clock.nanosec for _, c in bag['/clock']]
    assert clock[0] == 0 and all(b >= a for a, b in zip(clock, clock[1:]))
    assert bag['/tf'][0][0] == 0 and bag['/joint_states'][0][0] == 0
    assert all(t == c.clock.sec * 10 ** 9 + c.clock.nanosec for t, c in bag['/clock'])


def test_metadata_counts_match_the_mcap_summary(run_dir):
    """The per-topic counts of metadata.yaml equal the MCAP summaries of its files."""
    import yaml
    from mcap.reader import make_reader
    meta = yaml.safe_load((run_dir / 'bag' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    declared = {t['topic_metadata']['name']: t['message_count']
                for t in info['topics_with_message_count']}
    stats: Dict[str, int] = {}
    for name in info['relative_file_paths']:
        with open(run_dir / 'bag' / name, 'rb') as f:
            summary = make_reader(f).get_summary()
        for c, n in summary.statistics.channel_message_counts.items():
            topic = summary.channels[c].topic
            stats[topic] = stats.get(topic, 0) + n
    # A topic without messages has no statistics entry in MCAP; metadata.yaml lists it.
    assert {topic: stats.get(topic, 0) for topic in declared} == declared
    assert set(stats) <= set(declared) and info['message_count'] == sum(stats.values())


def test_paper_metadata_and_urdf_attachment(run_dir):
    """The gait parameters and report are MCAP metadata, the URDF an attachment."""
    from mcap.reader import make_reader
    with open(next((run_dir / 'bag').glob('*.mcap')), 'rb') as f:
        reader = make_reader(f)
        names = {m.name for m in reader.iter_metadata()}
        attachments = {a.name for a in reader.iter_attachments()}
    assert {'gait_parameters', 'gait_report', 'recorder_stats'} <= names
    assert any(a.endswith('.urdf') for a in attachments)


def test_the_served_gait_is_the_demos_plan(run_dir):
    """The server's ~/report in the bag describes the gait the demo planned (cross-check)."""
    from biped_gait.analysis.walk_analysis import read_walk
    from biped_gait.gait.parameters import default_parameters, GaitParameters
    from biped_gait.gait.synthesis import synthesize
    from biped_gait.ros.demo import plan_mismatches
    params = GaitParameters.from_mapping(_gait_parameters(run_dir), default_parameters())
    plan = synthesize(params).report.as_dict()
    assert plan_mismatches(plan, read_walk(run_dir / 'bag').report) == []
