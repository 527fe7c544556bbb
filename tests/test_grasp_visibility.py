"""benchmarks/grasp_visibility.py: the part's pixels move with its offset in the wrist camera, and a
wrist camera given on the command line is the one rendered (its offset views are
rlt.vla.perception.grasp_views, tested in test_perception)."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner
from conftest import load_benchmark

from rlt.envs import scene
from rlt.envs.registry import make_env, make_teleop


def test_the_part_moves_in_the_wrist_camera():
    gv = load_benchmark("grasp_visibility")
    env = make_env("ethernet", "full", image_size=32, render=False)
    part = env.graspables[0]
    obs, _ = env.reset(seed=3)
    d = gv.approach_until(env, make_teleop(env, seed=3), obs, part.side, part.body, 0.045)
    assert d is not None and np.hypot(d[0], d[1]) < gv.NEAR and d[2] < 0.045
    qadr = env.model.jnt_qposadr[env.model.body_jntadr[env.model.body(part.body).id]]
    q = env.data.qpos[qadr:qadr + 7].copy()
    here = gv.part_centroid(env, qadr, q, (0.0, 0.0))
    moved = gv.part_centroid(env, qadr, q, (0.01, 0.0))
    assert here["right_wrist"][1] > 0 and abs(moved["right_wrist"][0][0] - here["right_wrist"][0][0]) > 1.0
    np.testing.assert_array_equal(env.data.qpos[qadr:qadr + 7], q)  # the part is put back
    env.close()


def test_a_wrist_camera_from_the_command_line_is_rendered():
    gv = load_benchmark("grasp_visibility")
    before = dict(scene.WRIST_CAMERA)
    try:
        args = ["--seeds", "3", "--above", "0.045", "--image-size", "32"]
        result = CliRunner().invoke(gv.main, args + ["--wrist-pos", "0 -0.015 -0.015",
                                                     "--wrist-xyaxes", "1 0 0 0 0.92 0.39"])
        default = CliRunner().invoke(gv.main, args)
        assert result.exit_code == 0 == default.exit_code, result.output + default.output
        assert "'pos': '0 -0.015 -0.015'" in result.output

        def wrist(out):  # the right wrist camera's cell of the measurement line
            return out.splitlines()[1].split("right_wrist")[1]

        assert wrist(result.output) != wrist(default.output)  # another camera, other pixels
        bad = CliRunner().invoke(gv.main, ["--wrist-pos", "0 0"])
        assert bad.exit_code != 0 and "--wrist-pos" in bad.output
    finally:
        scene.WRIST_CAMERA = before
