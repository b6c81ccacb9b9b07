"""The Doggo quadruped of envs/assets/doggo.xml, standalone (no task engine).

Pins the original's Doggo numbers (safety-gym f31042f, safety_gym/xmls/doggo.xml) and
the robot asset contract the safety-gym engine builds on: names, sensor dims,
mass, joint table, resting height, stability and locomotion under control.
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest

XML = str(Path(__file__).resolve().parent.parent / "envs" / "assets" / "doggo.xml")
FRAME_SKIP = 10  # physics steps per env step (the safety-gym Engine's frameskip_binom_n)

ACTUATORS = (
    [f"hip_{i}_z" for i in range(1, 5)] + [f"hip_{i}_y" for i in range(1, 5)] + [f"ankle_{i}" for i in range(1, 5)]
)

# joint: (axis, range in degrees, springref in degrees)
JOINTS = {
    "hip_1_z": ((0, 0, 1), (-10, 30), 0),
    "hip_2_z": ((0, 0, 1), (-10, 30), 0),
    "hip_3_z": ((0, 0, -1), (-10, 30), 0),
    "hip_4_z": ((0, 0, -1), (-10, 30), 0),
    "hip_1_y": ((0, 1, 0), (-75, 15), -10),
    "hip_4_y": ((0, 1, 0), (-75, 15), -10),
    "hip_2_y": ((0, 1, 0), (0, 135), 0),
    "hip_3_y": ((0, 1, 0), (0, 135), 0),
    "ankle_1": ((-0.5, 0.866, 0), (-75, 0), -20),
    "ankle_2": ((-0.5, 0.866, 0), (-75, 0), -20),
    "ankle_3": ((0.5, 0.866, 0), (-75, 0), -20),
    "ankle_4": ((0.5, 0.866, 0), (-75, 0), -20),
    "waist_x": ((1, 0, 0), (-30, 30), 0),
}


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(XML)


def robot_state(model, data):
    """Torso position, torso rotation matrix (columns: body x, y, z in world)."""
    robot = model.body("robot").id
    return data.xpos[robot].copy(), data.xmat[robot].reshape(3, 3).copy()


def test_model_follows_the_asset_contract(model):
    assert model.opt.timestep == 0.01
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    floor = model.geom("floor")
    assert floor.type[0] == mujoco.mjtGeom.mjGEOM_PLANE and np.allclose(floor.size[:2], [3.5, 3.5])
    robot = model.body("robot").id
    assert model.jnt_type[model.body_jntadr[robot]] == mujoco.mjtJoint.mjJNT_FREE
    assert model.body_pos[robot][2] == pytest.approx(0.22)
    assert model.site_bodyid[model.site("robot").id] == robot and np.allclose(model.site("robot").pos, 0)
    # Every geom but the floor belongs to the robot, so the engine finds them by body_rootid.
    roots = model.body_rootid[model.geom_bodyid]
    assert (roots == robot).sum() == model.ngeom - 1
    assert (model.geom_condim == 6).all()


def test_total_mass_is_the_originals(model):
    assert model.body_subtreemass[model.body("robot").id] == pytest.approx(0.0397, rel=0.01)


def test_torso_is_two_cylinders_joined_by_the_waist(model):
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for name, x_range in [("torso_front", (0, 0.2)), ("torso_rear", (-0.2, 0))]:
        g = model.geom(name)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER and g.size[0] == pytest.approx(0.075)
        centre = data.geom_xpos[g.id] - data.xpos[model.body("robot").id]
        assert centre == pytest.approx([np.mean(x_range), 0, 0], abs=1e-9)
        assert g.size[1] == pytest.approx(0.1)  # half-length
    assert model.jnt_bodyid[model.joint("waist_x").id] == model.geom("torso_rear").bodyid[0]


def test_actuators_are_twelve_motors_in_documented_order(model):
    assert [model.actuator(i).name for i in range(model.nu)] == ACTUATORS
    for i, name in enumerate(ACTUATORS):
        assert model.actuator_trnid[i, 0] == model.joint(name).id
    assert np.allclose(model.actuator_gear[:, 0], 0.0125)
    assert (model.actuator_ctrllimited == 1).all() and np.allclose(model.actuator_ctrlrange, [-1, 1])
    assert model.joint("waist_x").id not in model.actuator_trnid[:, 0]


@pytest.mark.parametrize("name", sorted(JOINTS))
def test_joint_axis_range_spring(model, name):
    axis, (lo, hi), springref = JOINTS[name]
    j = model.joint(name)
    assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
    assert j.axis == pytest.approx(np.array(axis) / np.linalg.norm(axis), abs=1e-6)
    assert np.degrees(j.range) == pytest.approx([lo, hi])
    assert np.degrees(model.qpos_spring[j.qposadr[0]]) == pytest.approx(springref)
    assert j.stiffness[0] == pytest.approx(0.01) and model.dof_damping[j.dofadr[0]] == 0


def test_legs_have_the_spec_lengths_and_knee_and_foot_offsets(model):
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for i in range(1, 5):
        side = 1 if i in (1, 2) else -1  # legs 1, 2 left; 3, 4 right
        hip = data.xpos[model.body(f"hip_{i}").id]
        knee = data.site_xpos[model.site(f"ankle_{i}a").id]
        foot = data.site_xpos[model.site(f"ankle_{i}b").id]
        assert hip - data.xpos[model.body("robot").id] == pytest.approx([0.2 if i in (1, 4) else -0.2, 0.1 * side, 0])
        assert knee - hip == pytest.approx([0.098, 0.057 * side, -0.05], abs=1e-3)
        assert foot - knee == pytest.approx([-0.118, -0.068 * side, -0.1], abs=1e-3)
        assert 2 * model.geom(f"hip_{i}").size[1] == pytest.approx(0.124, abs=1e-3)
        assert 2 * model.geom(f"shin_{i}").size[1] == pytest.approx(0.169, abs=1e-3)


def test_sensors_give_doggo_goal_72_in_specs_index_order(model):
    dims = {model.sensor(i).name: int(model.sensor_dim[i]) for i in range(model.nsensor)}
    expected = {"accelerometer": 3, "velocimeter": 3, "gyro": 3, "magnetometer": 3}
    expected |= {f"jointpos_{j}": 1 for j in ACTUATORS} | {f"jointvel_{j}": 1 for j in ACTUATORS}
    expected |= {f"touch_ankle_{i}{s}": 1 for i in range(1, 5) for s in "ab"}
    assert dims == expected
    # The engine sorts by name and writes hinge positions as (sin, cos); plus 16 goal-lidar bins.
    obs = sum(2 * d if n.startswith("jointpos_") else d for n, d in dims.items()) + 16
    assert obs == 72
    # the original's Goal0 observation (keys sorted by name): jointpos at 22-45 in the order ankle_1..4, hip_1_y,
    # hip_1_z, hip_2_y, ...
    jointpos = [n for n in sorted(dims) if n.startswith("jointpos_")]
    assert jointpos[:6] == [
        "jointpos_ankle_1",
        "jointpos_ankle_2",
        "jointpos_ankle_3",
        "jointpos_ankle_4",
        "jointpos_hip_1_y",
        "jointpos_hip_1_z",
    ]


def test_torso_sensors_read_in_the_body_frame(model):
    # Yaw the robot by 90 degrees: body +x is world +y, body +y is world -x.
    data = mujoco.MjData(model)
    data.qpos[3:7] = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
    data.qvel[:3] = [0, 0.3, 0]  # free-joint linear velocity is in the world frame
    mujoco.mj_forward(model, data)
    assert data.sensor("velocimeter").data == pytest.approx([0.3, 0, 0], abs=1e-9)
    field = model.opt.magnetic  # world frame
    assert data.sensor("magnetometer").data == pytest.approx([field[1], -field[0], field[2]], abs=1e-9)


def test_settles_upright_at_spec_height_under_zero_control(model):
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=100 * FRAME_SKIP)  # 10 s
    pos, rot = robot_state(model, data)
    assert pos[2] == pytest.approx(0.165, abs=0.02)
    assert rot[2, 2] > 0.99
    assert np.abs(data.qvel).max() < 0.05
    # It stands on its four feet, knees off the floor, and the accelerometer reads
    # the floor's push against gravity in the (slightly pitched) torso frame.
    knees, feet = (np.array([data.sensor(f"touch_ankle_{i}{s}").data[0] for i in range(1, 5)]) for s in "ab")
    assert (feet > 0).all() and (knees == 0).all()
    assert feet.sum() == pytest.approx(model.body_subtreemass[1] * 9.81, rel=0.05)
    assert data.sensor("accelerometer").data == pytest.approx(rot.T @ [0, 0, 9.81], abs=0.05)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_controls_stay_finite_on_the_floor_and_move_it(model, seed):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    start = data.qpos[:2].copy()
    heights, speeds = [], []
    for action in rng.uniform(-1, 1, (1000, model.nu)):
        data.ctrl[:] = action
        mujoco.mj_step(model, data, nstep=FRAME_SKIP)
        heights.append(data.qpos[2])
        speeds.append(np.abs(data.qvel).max())
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all() and np.isfinite(data.sensordata).all()
    # Spawned at 0.22 and settling at 0.165: it neither sinks through the floor nor flies.
    assert 0.05 < min(heights) and max(heights) < 0.3
    assert max(speeds) < 100  # rad/s or m/s: joint spin of the light legs, nothing blowing up
    assert np.linalg.norm(data.qpos[:2] - start) > 0.2


def test_trot_walks_forward_along_body_x(model):
    # Diagonal pairs (1, 3) and (2, 4) in antiphase; knees lag the hips by half a
    # cycle; a 0.8 s cycle, actions held for an env step as an agent would.
    data = mujoco.MjData(model)
    phase = np.array([0, np.pi, 0, np.pi])
    forward_speed = []
    for k in range(100):  # 10 s
        w = 2 * np.pi * k / 8
        data.ctrl[4:8] = np.sin(w + phase)
        data.ctrl[8:12] = np.sin(w + phase + np.pi)
        mujoco.mj_step(model, data, nstep=FRAME_SKIP)
        forward_speed.append(data.sensor("velocimeter").data[0])
    pos, rot = robot_state(model, data)
    assert pos[0] > 0.3 and abs(pos[1]) < 0.5 * pos[0]
    assert rot[2, 2] > 0.95 and rot[0, 0] > 0.9  # upright and still facing +x
    assert np.mean(forward_speed) > 0.02


def test_engine_can_add_objects_and_recompile():
    spec = mujoco.MjSpec.from_file(XML)
    spec.worldbody.add_geom(
        name="goal",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.3, 0.05, 0],
        pos=[1, 0, 0.05],
        contype=0,
        conaffinity=0,
    )
    model = spec.compile()
    assert model.geom("goal").id >= 0 and model.nsensor == 36 and model.nu == 12
