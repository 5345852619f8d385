"""Where logs are written and read: no overwriting by surprise, no symlinks followed, no FIFOs
or devices opened, and a flush deadline that does not wait for the writer.

References: the file system itself (what is at the path afterwards, what a symlink's target
holds), and the bytes on disk while the writer is stalled (read by a second reader, the
salvage pass, while the recorder is still open).
"""
import importlib.util
import os
import threading
import time

import numpy as np
import pytest

from gearbox.core.errors import LogError
from gearbox.fmi.build import GEARBOX_FMU_SCRIPT, write_build_info
from gearbox.io.log_reader import read_log
from gearbox.io.log_salvage import log_info, recover
from gearbox.io.recorder import Recorder


def test_refuses_to_overwrite_when_asked_not_to(tmp_path):
    path = tmp_path / "mine.mcap"
    path.write_bytes(b"somebody's notes\n")
    with pytest.raises(LogError, match="exists and this run did not create it"):
        Recorder(path, kind="test", overwrite=False)
    assert path.read_bytes() == b"somebody's notes\n"
    with Recorder(path, kind="test", overwrite=True, follow_symlinks=False) as rec:
        rec.add_channel("/x", ["a"]).write(0, [1.0])
    assert read_log(path).topics["/x"].values.tolist() == [[1.0]]


def test_does_not_follow_symlinks(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_bytes(b"keep me\n")
    link = tmp_path / "log.mcap"
    link.symlink_to(target)
    for overwrite in (True, False):
        with pytest.raises(LogError, match="symbolic link|exists"):
            Recorder(link, kind="test", overwrite=overwrite, follow_symlinks=False)
    assert target.read_bytes() == b"keep me\n" and link.is_symlink()
    dangling = tmp_path / "dangling.mcap"
    dangling.symlink_to(tmp_path / "nowhere" / "x")
    with pytest.raises(LogError):
        Recorder(dangling, kind="test", overwrite=False, follow_symlinks=False)
    assert not (tmp_path / "nowhere").exists()


def test_fifo_and_devices_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    done = []

    def attempt():
        for call in (read_log, log_info, lambda p: recover(p, tmp_path / "out.mcap")):
            with pytest.raises(LogError, match="FIFO, not a regular file"):
                call(fifo)
        with pytest.raises(LogError, match="device, not a regular file"):
            read_log("/dev/zero")
        with pytest.raises(LogError):
            Recorder(fifo, kind="test", follow_symlinks=False)
        done.append(True)
    worker = threading.Thread(target=attempt, daemon=True)
    worker.start()
    worker.join(20)
    assert done == [True], "a FIFO blocked (or the checks failed)"


def test_flush_thread_writes_while_the_writer_stalls(tmp_path):
    """Rows written, then the writer stalls: they reach the file within the interval, with no
    further call of the writer (read back by the salvage pass while the recorder is open)."""
    path = tmp_path / "stall.mcap"
    rec = Recorder(path, kind="test", flush_interval_s=0.2)
    ch = rec.add_channel("/x", ["a", "b"])
    for i in range(10):
        ch.write(i, [i, 2 * i])                   # buffered (buffer_rows 512)
    deadline = time.monotonic() + 5
    while log_info(path)["topics"].get("/x", {}).get("messages", 0) < 10:
        assert time.monotonic() < deadline, "the stalled writer's rows never reached the file"
        time.sleep(0.02)
    rec.finish()
    assert np.array_equal(read_log(path).topics["/x"].values[:, 1], 2 * np.arange(10))


def _slave(tmp_path):
    spec = importlib.util.spec_from_file_location("gearbox_fmu_slave_paths", GEARBOX_FMU_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    resources = tmp_path / "resources"
    resources.mkdir()
    write_build_info(resources)
    return module.Gearbox, resources


def _initialise(cls, resources, log_path, overwrite=None):
    slave = cls(instance_name="g", resources=str(resources))
    refs = {v.name: v.value_reference for v in slave.vars.values()}
    slave.set_string([refs["log_path"]], [str(log_path)])
    if overwrite is not None:
        slave.set_boolean([refs["log_overwrite"]], [overwrite])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def test_fmu_log_path_neither_overwrites_nor_follows_links(tmp_path):
    cls, resources = _slave(tmp_path)
    other = tmp_path / "other.mcap"
    other.write_bytes(b"not ours\n")
    slave = _initialise(cls, resources, other)
    assert not slave.do_step(0.0, 1e-4)
    assert any("refusing to overwrite" in m.msg for m in slave.log_queue)
    assert other.read_bytes() == b"not ours\n"
    link = tmp_path / "link.mcap"
    link.symlink_to(other)
    slave = _initialise(cls, resources, link, overwrite=True)
    assert not slave.do_step(0.0, 1e-4)
    assert other.read_bytes() == b"not ours\n"
    slave = _initialise(cls, resources, other, overwrite=True)      # asked for: replaced
    assert slave.do_step(0.0, 1e-4)
    slave.terminate()
    assert read_log(other).run["kind"] == "fmu"
    fresh = tmp_path / "fresh.mcap"
    slave = _initialise(cls, resources, fresh)
    assert slave.do_step(0.0, 1e-4)
    slave.terminate()
    assert read_log(fresh).status == "ok"


def test_points_kept_by_a_transient_log_reach_the_file_while_the_run_stalls(tmp_path):
    from gearbox.io.description_file import embedded_text, parse_text
    from gearbox.io.runlog import TransientLog
    from gearbox.model.settings import ModelSettings, build
    from gearbox.transient.methods import create_stepper
    from gearbox.transient.step_io import StepInputs

    text = embedded_text("config1")
    stepper = create_stepper(build(parse_text(text), ModelSettings()), "fast")
    path = tmp_path / "t.mcap"
    log = TransientLog(path, stepper=stepper, description_text=text,
                       model_settings=ModelSettings(), communication_step_s=1e-4,
                       flush_interval_s=0.2)
    inputs = StepInputs(30.0)
    for k in range(1, 21):                       # 21 points kept (a block is 256)
        stepper.advance(k * 1e-4, inputs)
        log.record(inputs, stepper)
    deadline = time.monotonic() + 5
    while log_info(path)["topics"].get("/gear/outputs", {}).get("messages", 0) < 21:
        assert time.monotonic() < deadline, "kept points never reached the file"
        time.sleep(0.02)
    log.finish()
    assert read_log(path).metadata["run_end"]["points"] == "21"
