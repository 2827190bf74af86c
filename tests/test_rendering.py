"""Rendering: rgb_array frames, videos, and the rerun mode."""

import sys
import types
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

import sim
import sim.physics
from sim import rendering
from viz.replay import read_component, read_static


def test_render_modes_are_declared_with_the_frame_rate_of_dt():
    env = sim.PredatorPreyEnv()
    assert env.metadata == {"render_modes": ["rgb_array", "rerun"], "render_fps": 10.0}
    slow = sim.PredatorPreyEnv(config=replace(sim.DEFAULT_CONFIG, dt=0.25))
    assert slow.metadata["render_fps"] == 4.0 and env.metadata["render_fps"] == 10.0
    with pytest.raises(ValueError, match="unknown render_mode 'human'; known: rgb_array, rerun"):
        sim.PredatorPreyEnv(render_mode="human")


def test_rgb_array_frame_draws_the_arena_at_30_pixels_per_metre():
    """Seed 0's layout (see the layout test): 8 m of arena in 256 - 2 * 8 pixels, so the point
    (x, y) lies in pixel row floor(8 + (4 - y) * 30), column floor(8 + (x + 4) * 30)."""
    env = sim.PredatorPreyEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    pixel = {  # (row, col): colour
        (0, 0): rendering.WALL_COLOR, (7, 128): rendering.WALL_COLOR,
        (23, 23): rendering.FLOOR_COLOR,                 # (-3.5, 3.5): nothing there
        (38, 195): rendering.PREY_COLOR,                 # the prey at (2.256, 2.972)
        (38, 206): rendering.FLOOR_COLOR,                # 0.36 m right of it: outside 0.3 m
        (78, 151): rendering.PREDATOR_COLOR,             # predator 0 at (0.768, 1.652), seen
        (235, 196): rendering.HIDDEN_PREDATOR_COLOR,     # predator 2 at (2.274, -3.580), unseen
        (174, 155): rendering.OBSTACLE_COLOR,            # obstacle 0 at (0.931, -1.565)
    }
    for (row, col), color in pixel.items():
        assert tuple(frame[row, col]) == color, (row, col)
    for action in (1, 1, 4):
        env.step(action)
        assert env.render().shape == (256, 256, 3)
    small = sim.PredatorPreyEnv(config=replace(sim.DEFAULT_CONFIG, half_size=3.0, mask_value=-4.0),
                                render_mode="rgb_array")
    small.reset(seed=0)
    assert small.render().shape == (256, 256, 3)


def test_record_video_accepts_the_rgb_array_frames(tmp_path, monkeypatch):
    # RecordVideo needs moviepy only to encode; without it, a stub lets the wrapper be built.
    try:
        import moviepy  # noqa: F401
    except ImportError:
        monkeypatch.setitem(sys.modules, "moviepy", types.ModuleType("moviepy"))
    env = gym.make(sim.ENV_ID, render_mode="rgb_array")
    video = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"),
                                     episode_trigger=lambda _: True, disable_logger=True)
    video.reset(seed=0)
    for _ in range(5):
        video.step(4)
    frames = video.recorded_frames
    assert len(frames) == 6  # the reset's frame and one per step
    assert {(f.shape, f.dtype.name) for f in frames} == {((256, 256, 3), "uint8")}
    assert video.frames_per_sec == 10.0
    video.recording, video.recorded_frames = False, []  # nothing to encode
    video.close()


def test_rerun_mode_logs_the_positions_to_the_active_recording(tmp_path):
    path = tmp_path / "env.rrd"
    stream = rr.RecordingStream("bayes-lab-test")
    stream.save(path)
    env = sim.PredatorPreyEnv(render_mode="rerun")
    logged = []
    with stream:
        for seed in (0, 1):
            env.reset(seed=seed)
            for action in (None, 1, 0):
                if action is not None:
                    env.step(action)
                assert env.render() is None
                logged.append(env.world.positions())
    stream.flush()
    stream.disconnect()
    steps, agents = read_component(path, "env/agents", "Points2D:positions")
    _, obstacles = read_component(path, "env/arena/obstacles", "Points2D:positions")
    assert steps.tolist() == [0, 1, 2, 2, 3, 4]  # this env's steps so far, over both episodes
    times = sorted(t for chunk in RrdReader(path).stream() if chunk.entity_path == "/env/agents"
                   for t in zip(chunk.to_record_batch().column("step").to_pylist(),
                                chunk.to_record_batch().column("episode").to_pylist(),
                                strict=True))
    assert times == [(0, 0), (1, 0), (2, 0), (2, 1), (3, 1), (4, 1)]  # (step, episode)
    logged = np.array(logged, dtype=np.float32)
    assert np.array_equal(agents, logged[:, :4]) and np.array_equal(obstacles, logged[:, 4:])
    assert read_static(path, "env/arena/walls", "LineStrips2D:strips").size > 0
