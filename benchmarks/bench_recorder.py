"""Offline throughput of the bag writer for 1-point JointTrajectory-sized messages.

Writes pre-serialised ``trajectory_msgs/msg/JointTrajectory`` messages (6 joints,
one point with positions, velocities, accelerations and efforts: 364 bytes of CDR)
through :class:`biped_gait.bag.BagWriter` into a temporary bag, per chunk
compression, and reports messages/s, payload MB/s and the compression ratio
(payload bytes / ``.mcap`` size). ``mcap.writer.Writer`` on its own is measured
too, as the floor the wrapper adds to. No ROS is needed (the messages are
serialised with the rosbags typestore).

Run ``python benchmarks/bench_recorder.py [--messages N] [--quick]``; :func:`run` returns the
rows for a collecting runner.
"""

import argparse
import math
from pathlib import Path
import tempfile
import time
from typing import Dict, List, Sequence

from mcap.writer import Writer

from biped_gait.bag import BagWriter, Compression
from biped_gait.bag.msgdefs import full_definition, jazzy_typestore

JOINTS = ['left_hip', 'left_knee', 'left_ankle', 'right_hip', 'right_knee', 'right_ankle']
TYPE = 'trajectory_msgs/msg/JointTrajectory'
DEFAULT_MESSAGES = 100_000
_DISTINCT = 1000  # different messages cycled through (identical ones compress unrealistically)
_T0 = 1_700_000_000_000_000_000  # [ns]
_PERIOD_NS = 1_000_000           # 1 kHz stream


def trajectory_messages(count: int = _DISTINCT) -> List[bytes]:
    """Serialised 1-point JointTrajectory messages of a 1 kHz gait-like sweep."""
    store = jazzy_typestore()
    types = store.types
    result = []
    for k in range(count):
        t = k * 1e-3
        stamp_ns = _T0 + k * _PERIOD_NS
        q = [0.4 * math.sin(2 * math.pi * (t + 0.1 * j)) for j in range(6)]
        point = types['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=_array(q), velocities=_array([2.5 * v for v in q]),
            accelerations=_array([-15.0 * v for v in q]),
            effort=_array([30.0 * v for v in q]),
            time_from_start=types['builtin_interfaces/msg/Duration'](sec=0, nanosec=1_000_000))
        header = types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=stamp_ns // 10 ** 9,
                                                       nanosec=stamp_ns % 10 ** 9),
            frame_id='base_link')
        message = types[TYPE](header=header, joint_names=JOINTS, points=[point])
        result.append(bytes(store.serialize_cdr(message, TYPE)))
    return result


def _array(values: Sequence[float]) -> object:
    import numpy as np
    return np.array(values, dtype=np.float64)


def _bag_writer(directory: Path, compression: Compression, payloads: List[bytes],
                messages: int) -> Dict[str, float]:
    writer = BagWriter(directory / f'bag_{compression.value}', compression=compression)
    writer.start()
    writer.add_topic('/joint_trajectory', TYPE)  # schema text and type hash: cached after once
    start = time.perf_counter()
    write = writer.write
    distinct = len(payloads)
    for i in range(messages):
        write('/joint_trajectory', payloads[i % distinct], _T0 + i * _PERIOD_NS)
    writer.finish()
    seconds = time.perf_counter() - start
    return {'seconds': seconds,
            'file_bytes': sum(path.stat().st_size for path in writer.mcap_paths)}


def _raw_mcap(directory: Path, compression: Compression, payloads: List[bytes],
              messages: int) -> Dict[str, float]:
    path = directory / f'raw_{compression.value}.mcap'
    with open(path, 'wb') as file:
        writer = Writer(file, compression=compression.mcap_type)
        writer.start(profile='ros2', library='bench')
        schema = writer.register_schema(TYPE, 'ros2msg', full_definition(TYPE).encode())
        channel = writer.register_channel('/joint_trajectory', 'cdr', schema)
        start = time.perf_counter()
        add = writer.add_message
        distinct = len(payloads)
        for i in range(messages):
            log_time = _T0 + i * _PERIOD_NS
            add(channel_id=channel, log_time=log_time, data=payloads[i % distinct],
                publish_time=log_time)
        writer.finish()
        seconds = time.perf_counter() - start
    return {'seconds': seconds, 'file_bytes': path.stat().st_size}


def run(quick: bool = False, messages: int = DEFAULT_MESSAGES) -> List[Dict[str, object]]:
    """Measure; one row per (writer, compression, quantity).

    Returns:
        Rows ``{'benchmark', 'value', 'unit', 'note'}``.
    """
    payloads = trajectory_messages()
    size = sum(len(p) for p in payloads) / len(payloads)
    payload_bytes = size * messages
    rows: List[Dict[str, object]] = []
    with tempfile.TemporaryDirectory(prefix='bench_recorder_') as tmp:
        directory = Path(tmp)
        for compression in (Compression.ZSTD, Compression.LZ4, Compression.NONE):
            for label, measure in (('bag_writer', _bag_writer), ('mcap_writer', _raw_mcap)):
                result = measure(directory, compression, payloads, messages)
                seconds = result['seconds']
                what = ('BagWriter.write loop + finish (summary, metadata.yaml, fsync)'
                        if label == 'bag_writer' else 'mcap.writer.Writer loop + finish')
                note = (f'{messages} msgs of {size:.0f} B, 1 MiB chunks, default split '
                        f'limits; {what}')
                name = f'recorder.{label}.{compression.value}'
                rows += [
                    {'benchmark': f'{name}.rate', 'value': messages / seconds,
                     'unit': 'msg/s', 'note': note},
                    {'benchmark': f'{name}.throughput', 'value': payload_bytes / seconds / 1e6,
                     'unit': 'MB/s', 'note': 'payload bytes'},
                    {'benchmark': f'{name}.ratio', 'value': payload_bytes / result['file_bytes'],
                     'unit': 'x', 'note': 'payload bytes / file bytes'},
                ]
    rows += live_drops(15.0 if quick else 60.0)
    return rows


def live_drops(seconds: float) -> List[Dict[str, object]]:
    """Recorder drops live: gait_server + biped_sim (recording) at 500 Hz and 1 kHz."""
    from soak import soak
    out = []
    for rate in (500, 1000):
        r = soak(seconds / 60.0, rate, warmup=3.0, quiet=True)
        note = (f"{seconds:g} s walking, {r['received']} received, "
                f"{r['missed_ticks']} missed setpoint ticks, falls {r['falls']}")
        out.append({'benchmark': f'recorder live drops at {rate} Hz', 'value': r['dropped'],
                    'unit': 'msgs', 'note': note})
    return out


def _table(rows: List[Dict[str, object]]) -> str:
    width = max(len(str(r['benchmark'])) for r in rows)
    lines = [f'{"benchmark":<{width}}  {"value":>12}  unit   note']
    for row in rows:
        lines.append(f'{row["benchmark"]:<{width}}  {row["value"]:>12.1f}  '
                     f'{row["unit"]:<5}  {row["note"]}')
    return '\n'.join(lines)


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--messages', type=int, default=DEFAULT_MESSAGES)
    parser.add_argument('--quick', action='store_true', help='15 s live runs instead of 60 s')
    args = parser.parse_args()
    print(_table(run(quick=args.quick, messages=args.messages)))


if __name__ == '__main__':
    main()
