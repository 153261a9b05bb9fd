"""The real rig's figures on its stand-ins (the same as tests/study/test_hardware.py): the robots'
firmware under simavr in real time moving robots that a stand-in Tracker films at 240 Hz, OpenCV
reading a video file as the webcam, the Omega 3 driver on a stand-in SDK, the participant's window
(SDL's dummy driver unless DISPLAY is set). Prints the preflight's findings (VICON's rate and
longest gap, each link's round trip, the camera's rate and picture age, the Omega 3's rate),
then, over N trials of T seconds, the trial loop's lateness (p99 and worst per second, missed
instants) and the grasp error.

    .venv/bin/python benchmarks/rig.py [N=3] [T=5]

Needs avr-gcc, gcc and libsimavr-dev (the test command installs them).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2
import numpy as np

from devices.robot_model import DriveGeometry
from devices.screen.station import ParticipantScreen, PersonOperator
from study.check import check_devices
from study.hardware import Devices
from study.lab import screen_scene, start_pose
from study.logread import read_log
from study.record import record_trial
from study.rig import load_rig
from study.trial import TrialSetup
from tests.devices.avr import build
from tests.devices.floor import Floor


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 5.0
    if "DISPLAY" not in os.environ:
        os.environ["SDL_VIDEODRIVER"] = "dummy"
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        built = build(tmp)
        video = tmp / "fpv.avi"
        out = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (640, 480))
        rng = np.random.default_rng(1)
        for _ in range(30):
            out.write(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8))  # hard to compress
        out.release()
        setup = TrialSetup(condition="H/V", profile="hardware", time_limit=seconds)
        import socket

        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()
        floor = Floor(
            built, DriveGeometry(0.035, 0.22, 14.0), start_pose(setup), port, carry_back_s=0.5
        )
        rig_file = tmp / "bench.toml"
        rig_file.write_text(
            'kind = "hardware"\nparticipant = "person"\ninput = "omega"\n'
            '[master]\nsdk = "tests.devices.fake_dhd"\n'
            f"[robots]\nports = {json.dumps(floor.ptys)}\nwheel_radius = 0.035\ntrack = 0.22\n"
            "wheel_speed_limit = 14.0\nfootprint_radius = 0.13\n"
            f'[mocap]\nhost = "127.0.0.1"\nport = {port}\nobjects = ["robot1", "robot2"]\n'
            f'[camera]\nsource = "{video}"\nloop = true\n'
            "[object]\nhalf_length = 0.15\nhalf_width = 0.1\n"
        )
        rig = load_rig(rig_file)
        assert rig.hardware is not None
        screen = ParticipantScreen(screen_scene(setup.course), input="omega", pictures=True)
        screen.open()
        devices = Devices(rig.hardware, omega_sdk=rig.omega_sdk)
        try:
            print("preflight (study check):")
            for f in check_devices(devices, seconds=2.0, screen=screen):
                print(f"  {'ok  ' if f.ok else 'FAIL'} {f.device:<7} {f.detail}")
            assert devices.omega is not None
            lab = devices.lab(PersonOperator(screen), devices.omega)
            p99, worst, missed, el, pictures = [], [], [], [], []
            for k in range(trials):
                devices.begin(start_pose(setup), place_s=10.0)
                screen.begin()
                log = tmp / f"t{k}.mcap"
                result = record_trial(setup, log, trial_options={"lab": lab})
                devices.end()
                screen.end()
                data = read_log(log, ["/timing", "/camera/image"])
                timing = data.signal("/timing")
                p99 += timing["p99_lateness_s"].tolist()
                worst += timing["max_lateness_s"].tolist()
                missed += (timing["missed"] / timing["instants"]).tolist()
                el.append(result.metrics.eL_rms)
                pictures.append(len(data.images) / result.time)
                print(f"  trial {k + 1}: {result.outcome}, {result.time:.1f} s")
        finally:
            devices.close()
            screen.close()
            floor.close()
    print(f"{trials} trials of {seconds:g} s on the stand-ins (loop on the wall clock):")
    print(
        f"  loop lateness per second: p99 median {1e3 * statistics.median(p99):.2f} ms, "
        f"worst {1e3 * max(worst):.1f} ms; missed instants {100 * statistics.mean(missed):.1f} %"
    )
    print(f"  |eL| rms per trial: {', '.join(f'{1e3 * e:.2f} mm' for e in el)}")
    print(f"  pictures logged: {statistics.mean(pictures):.1f} per second")


if __name__ == "__main__":
    main()
