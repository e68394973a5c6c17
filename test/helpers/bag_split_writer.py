"""Test helper process: a BagWriter that splits, then waits to be killed.

Run as ``python test/helpers/bag_split_writer.py BAG_DIR``: writes numbered
``std_msgs/String`` messages (``data = '<i>'``, log time ``T0 + i`` ms) on
``/numbers`` into a bag that splits every ``--max-size`` bytes, and prints
``SPLIT <closed> <opened>`` at each split. Once the third file (``_2.mcap``)
holds ``--into-third`` messages, it flushes the open chunk to disk, prints
``FLUSHED <messages written>`` and sleeps until it is killed (it never finishes
the bag).
"""

import argparse
from pathlib import Path
import sys
import time

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from biped_gait.bag import BagWriter, Compression

T0 = 1_700_000_000_000_000_000  # [ns since the epoch]


def main() -> int:
    """Run the steps of the module docstring."""
    parser = argparse.ArgumentParser()
    parser.add_argument('bag', type=Path)
    parser.add_argument('--max-size', type=int, default=20_000)
    parser.add_argument('--into-third', type=int, default=50)
    options = parser.parse_args()
    splits = []

    def on_split(closed: Path, opened: Path) -> None:
        splits.append(opened)
        print(f'SPLIT {closed.name} {opened.name}', flush=True)

    writer = BagWriter(options.bag, compression=Compression.NONE, chunk_size=4096,
                       max_bag_size=options.max_size, max_bag_duration=0,
                       on_split=on_split)
    writer.start()
    writer.add_topic('/numbers', 'std_msgs/msg/String')
    writer.add_metadata('run', {'helper': 'bag_split_writer'})
    i = 0
    in_third = 0
    while in_third < options.into_third:
        text = f'{i} ' + 'x' * 80  # about 100 bytes a message
        writer.write('/numbers', serialize_message(String(data=text)), T0 + i * 1_000_000)
        i += 1
        if len(splits) >= 2:
            in_third += 1
    writer.flush()
    print(f'FLUSHED {i}', flush=True)
    while True:
        time.sleep(1.0)


if __name__ == '__main__':
    sys.exit(main())
