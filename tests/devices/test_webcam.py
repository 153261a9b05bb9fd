"""The webcam driver, with OpenCV reading a video file as the stand-in device, and its pictures
written to a real MCAP log and read back (by the project's reader and by the mcap-ros2 decoder,
which parses the ros2msg schema on its own)."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic

from devices.webcam import CameraError, Shot, Webcam, decode_jpeg
from study.log import TrialLog
from study.logformat import (
    IMAGE_SCHEMA,
    IMAGE_SCHEMA_NAME,
    IMAGE_TOPIC,
    decode_image,
    encode_image,
)
from study.logread import read_log

FRAMES = 45
FPS = 30.0


def level(k: int) -> int:
    """The grey level of frame k of the test video."""
    return 20 + 5 * k


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 320x240 MJPG video at 30 frames/s whose frame k is grey level(k) with a white square."""
    path = tmp_path_factory.mktemp("video") / "fpv.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), FPS, (320, 240))
    assert out.isOpened()
    for k in range(FRAMES):
        img = np.full((240, 320, 3), level(k), np.uint8)
        img[100:140, 140:180] = 255
        out.write(img)
    out.release()
    return path


def grey(img: np.ndarray) -> float:
    """The mean level of the frame outside the square."""
    return float(img[:60].mean())


def test_the_file_plays_at_its_rate_scaled_in_order(video: Path) -> None:
    cam = Webcam(str(video), size=(640, 480))
    try:
        assert cam.is_file
        assert cam.file_fps == pytest.approx(FPS)
        seen: list[tuple[int, int, float]] = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            shot = cam.latest()
            if shot is not None and (not seen or shot.seq != seen[-1][0]):
                seen.append((shot.seq, shot.t_ns, grey(shot.image)))
            time.sleep(0.002)
        elapsed = time.monotonic() - t0
    finally:
        cam.close()
    seqs = [s for s, _, _ in seen]
    assert seqs == sorted(seqs)
    assert len(set(seqs)) == len(seqs)
    rate = (seqs[-1] - seqs[0]) / elapsed
    assert 20 <= rate <= 36, rate  # the file's 30 frames/s, not as fast as it decodes
    # each picture is the frame its number says: the grey level goes up with the frame
    for seq, _, g in seen:
        assert g == pytest.approx(level(seq - 1), abs=3)
    times = [t for _, t, _ in seen]
    assert times == sorted(times)
    shot_img = cam.frame(0)
    assert isinstance(shot_img, np.ndarray)
    assert shot_img.shape == (480, 640, 3)


def test_jpeg_is_the_picture(video: Path) -> None:
    cam = Webcam(str(video), size=(320, 240), jpeg_quality=90)
    try:
        deadline = time.monotonic() + 5
        while cam.latest() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        shot = cam.latest()
    finally:
        cam.close()
    assert shot is not None
    assert shot.jpeg[:2] == b"\xff\xd8"
    back = decode_jpeg(shot.jpeg)
    assert back.shape == shot.image.shape
    assert np.abs(back.astype(int) - shot.image.astype(int)).mean() < 2.0
    assert back[120, 160].min() > 240  # the white square is where it was


def test_the_end_of_the_file_is_a_fault_unless_it_loops(video: Path) -> None:
    cam = Webcam(str(video), stale_s=0.3)
    try:
        deadline = time.monotonic() + 5
        while cam.fault() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert cam.fault() == f"camera {video}: no more frames"
        assert cam.captured == FRAMES
    finally:
        cam.close()
    looped = Webcam(str(video), loop=True)
    try:
        time.sleep(2.0)
        assert looped.fault() is None
        assert looped.captured > FRAMES
    finally:
        looped.close()


def test_a_missing_camera_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match=r"no such device or video file"):
        Webcam(str(tmp_path / "none.avi"))
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"not a video")
    with pytest.raises(CameraError, match=r"cannot open"):
        Webcam(str(bad))


def test_pictures_in_the_log_read_back(tmp_path: Path, video: Path) -> None:
    cam = Webcam(str(video), size=(320, 240))
    shots: list[Shot] = []
    try:
        while len(shots) < 5:
            s = cam.latest()
            if s is not None and (not shots or s.seq != shots[-1].seq):
                shots.append(s)
            time.sleep(0.005)
    finally:
        cam.close()
    path = tmp_path / "t.mcap"
    with TrialLog(path, {"condition": "H/V"}, images=True) as log:
        for s in shots:
            log.image(s.t_ns, s.jpeg)
    data = read_log(path)
    assert data.topics[IMAGE_TOPIC] == "foxglove_msgs/msg/CompressedImage"
    assert data.images == [(s.t_ns, s.jpeg) for s in shots]

    # an independent decoder of the ros2msg schema (mcap-ros2-support) reads the same fields
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(m.log_time, msg) for _, _, m, msg in reader.iter_decoded_messages()]
    assert len(decoded) == len(shots)
    for (t, msg), s in zip(decoded, shots, strict=True):
        assert t == data.start_ns + s.t_ns  # log time and the picture's stamp: the wall clock
        assert msg.timestamp.sec * 10**9 + msg.timestamp.nanosec == data.start_ns + s.t_ns
        assert bytes(msg.data) == s.jpeg
        assert msg.format == "jpeg"
        assert msg.frame_id == "camera"


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 5, 1000])
@pytest.mark.parametrize("frame_id", ["", "c", "camera", "fpv cam"])
def test_image_messages_round_trip(n: int, frame_id: str) -> None:
    """Every length and name (each alignment case) decodes to what was encoded, by the project's
    decoder and by mcap-ros2's decoder generated from the schema text."""
    data = bytes(range(256)) * (n // 256) + bytes(range(n % 256))
    t = 1_234_567_890_123
    msg = encode_image(t, data, "jpeg", frame_id)
    assert decode_image(msg) == (t, frame_id, data, "jpeg")
    theirs = generate_dynamic(IMAGE_SCHEMA_NAME, IMAGE_SCHEMA.decode())[IMAGE_SCHEMA_NAME](msg)
    assert (theirs.timestamp.sec, theirs.timestamp.nanosec) == (1234, 567_890_123)
    assert (theirs.frame_id, bytes(theirs.data), theirs.format) == (frame_id, data, "jpeg")
