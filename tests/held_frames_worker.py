"""A real ``splitinfer worker`` whose transport holds every frame it sends for HOLD_S before the
last chunk leaves: a delivery delayed by the host, as a busy machine would delay it.

    python tests/held_frames_worker.py HOLD_S --uav-id 0 --device rpi-560 --connect tcp/...
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    from devices.transport import ZenohTransport
    from devices.worker import main as worker_main
    from splitinfer.cli import build_parser
    from splitinfer.cli.worker_cmd import config_from_args
    from splitinfer.core.wire import FrameHeader

    hold_s = float(sys.argv[1])

    class HeldFrames(ZenohTransport):
        def send_chunk(self, dest, header, payload):
            if FrameHeader.from_bytes(header).sent_bytes:  # the frame's last chunk
                time.sleep(hold_s)
            super().send_chunk(dest, header, payload)

    args = build_parser().parse_args(["worker", *sys.argv[2:]])
    return worker_main(config_from_args(args), transport_cls=HeldFrames)


if __name__ == "__main__":
    sys.exit(main())
