"""The resume fingerprint covers the reference mode: a frame tracked from the previous one is reused
only when every image up to it is unchanged."""
import pytest

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.pipeline.frames import RunSettings, frame_inputs


@pytest.fixture
def job_files(tmp_path):
    frames = []
    for k in range(4):
        frames.append([tmp_path / f"{c}_{k}.png" for c in "LR"])
        for p in frames[-1]:
            p.write_bytes(f"image {p.name}".encode())
    cam = Camera(K=[[1000, 0, 50], [0, 1000, 50], [0, 0, 1]], image_size=(100, 100))
    return Rig({"L": cam, "R": Camera(K=cam.K, t=[-100.0, 0, 0], image_size=(100, 100))}), frames, tmp_path


@pytest.mark.parametrize("mode", ["dic", "hybrid"])
def test_previous_reference_frames_depend_on_every_earlier_image(job_files, mode):
    rig, frames, folder = job_files
    before = {ref: frame_inputs(RunSettings(rig, frames, folder / "out", mode=mode, reference=ref))
              for ref in ("first", "previous")}
    assert all(a["settings"] != b["settings"] for a, b in zip(before["first"], before["previous"]))
    frames[2][1].write_bytes(b"changed")
    after = {ref: frame_inputs(RunSettings(rig, frames, folder / "out", mode=mode, reference=ref))
             for ref in ("first", "previous")}
    # Against frame 0 only frame 2 changes; tracked from the previous frame, frame 2 and every later one.
    assert [a == b for a, b in zip(before["first"], after["first"])] == [True, True, False, True]
    assert [a == b for a, b in zip(before["previous"], after["previous"])] == [True, True, False, False]
