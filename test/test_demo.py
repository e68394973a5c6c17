"""The main job end to end, as ``make demo`` runs it, and its bag in independent readers.

One short demo run (real gait_server and biped_sim processes over DDS, own domain)
is shared by the tests of this module.
"""

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

STEPS = 3


@pytest.fixture(scope='module')
def run_dir(tmp_path_factory):
    """A finished demo run directory."""
    out = tmp_path_factory.mktemp('runs')
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([sys.executable, '-m', 'biped_gait.ros.demo', '--steps', str(STEPS),
                           '--out', str(out), '--timeout', '60'], capture_output=True,
                          text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    dirs = list(out.iterdir())
    assert len(dirs) == 1
    return dirs[0]


@pytest.fixture(scope='module')
def summary(run_dir):
    """The run's summary.json."""
    return json.loads((run_dir / 'summary.json').read_text())


def test_walked_without_falling_or_dropping(summary):
    """The demo walked the steps asked, did not fall and the recorder dropped nothing."""
    assert summary['steps'] >= STEPS and summary['falls'] == 0
    assert summary['recorder']['dropped'] == '0' and not summary['failures']


def test_simulation_follows_the_plan(summary):
    """Touchdowns within 5 ms of the plan, friction within mu, DS ZMP inside the support."""
    assert summary['touchdown_timing_error_max_ms'] < 5.0
    assert summary['max_friction_ratio'] < summary['friction_coefficient']
    assert summary['ds_zmp_margin_min_m'] > 0.0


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


def test_every_message_decodes_with_rosbags(run_dir):
    """The rosbags reader opens the bag directory and decodes every message from its schemas."""
    from rosbags.highlevel import AnyReader
    with AnyReader([run_dir / 'bag']) as reader:
        counts = {}
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    for topic in ('/joint_states', '/joint_trajectory', '/tf', '/robot_description',
                  '/biped_sim/events', '/gait_server/report'):
        assert counts.get(topic, 0) > 0, topic


def test_metadata_counts_match_the_mcap_summary(run_dir):
    """The per-topic counts of metadata.yaml equal the MCAP summary statistics."""
    import yaml
    from mcap.reader import make_reader
    meta = yaml.safe_load((run_dir / 'bag' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    declared = {t['topic_metadata']['name']: t['message_count']
                for t in info['topics_with_message_count']}
    with open(next((run_dir / 'bag').glob('*.mcap')), 'rb') as f:
        summary = make_reader(f).get_summary()
    stats = {summary.channels[c].topic: n
             for c, n in summary.statistics.channel_message_counts.items()}
    assert declared == stats and info['message_count'] == sum(stats.values())


def test_paper_metadata_and_urdf_attachment(run_dir):
    """The gait parameters and report are MCAP metadata, the URDF an attachment."""
    from mcap.reader import make_reader
    with open(next((run_dir / 'bag').glob('*.mcap')), 'rb') as f:
        reader = make_reader(f)
        names = {m.name for m in reader.iter_metadata()}
        attachments = {a.name for a in reader.iter_attachments()}
    assert {'gait_parameters', 'gait_report', 'recorder_stats'} <= names
    assert any(a.endswith('.urdf') for a in attachments)
