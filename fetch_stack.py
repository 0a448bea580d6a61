"""FetchStack: stack N blocks (1 to 6) into a tower, on Gymnasium-Robotics' Fetch robot.

The paper's multi-step task (Nair et al. 2018, Section V): N blocks lie on the table; the goal is a
tower at a random table location, one target per block, block 0 at the bottom and each level one
block height above the last. Gymnasium-Robotics has no stacking task, so this file builds one.

- Model: generated with mujoco.MjSpec from Gymnasium-Robotics' own FetchPickAndPlace model (robot,
  table, materials, meshes), its single block replaced by N blocks and N target sites. Nothing is
  written into the installed package; nothing is copied by hand.
- Observation: FetchPickAndPlace's layout generalised to N blocks, so that for N = 1 it equals
  FetchPickAndPlace's: grip_pos (3), block positions (3N), block positions relative to the gripper
  (3N), finger positions (2), block rotations as Euler angles (3N), block linear velocities relative to
  the gripper (3N), block angular velocities (3N), gripper velocity (3), finger velocities (2), the
  velocities times dt. achieved_goal: the N block positions; desired_goal: the N targets.
- Rewards: `sparse` (0 when every block is within distance_threshold of its target, else -1) or
  `step` (minus the number of blocks not at their target). Horizon 50 N.
- Observations are computed from addresses cached at construction, not from name look-ups, and
  from the positions and velocities of the state reached (recomputed after mj_step), so that a reset
  to a recorded state reproduces the recorded observation.

Registered as FetchStack1-v0 ... FetchStack6-v0; `oe.py --env FetchStack` means 2 blocks.
"""
from __future__ import annotations

import os

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

MAX_BLOCKS = 6
STEPS_PER_BLOCK = 50                     # horizon = 50 N: FetchPickAndPlace's 50 per block moved
BLOCK_HALF = 0.025                       # m, the FetchPickAndPlace block (5 cm cube)
N_SUBSTEPS = 20                          # as every Fetch task: 20 x 2 ms per step
DISTANCE_THRESHOLD = 0.05                # m, as FetchPickAndPlace
OBJ_RANGE = 0.15                         # m, blocks start within this of the gripper's start (x and y)
TARGET_RANGE = 0.15                      # m, the tower's base lies within this (x and y)
MIN_SEPARATION = 0.1                     # m between starting blocks and from the tower's base: the
                                         # open fingers span about 12 cm around the block they grasp
MIN_GRIPPER_DISTANCE = 0.1               # m from the gripper's start (FetchPickAndPlace uses 0.1)
BLOCK_COLOURS = [(0.8, 0.2, 0.2, 1), (0.2, 0.6, 0.2, 1), (0.2, 0.3, 0.8, 1),
                 (0.85, 0.7, 0.1, 1), (0.6, 0.2, 0.7, 1), (0.1, 0.7, 0.7, 1)]
INITIAL_QPOS = {"robot0:slide0": 0.405, "robot0:slide1": 0.48, "robot0:slide2": 0.0}
GRIPPER_START_OFFSET = np.array([-0.498, 0.005, -0.431 + 0.2])   # FetchPickAndPlace's _env_setup
GRIPPER_DOWN = np.array([1.0, 0.0, 1.0, 0.0])
DEFAULT_CAMERA = {"distance": 1.0, "azimuth": 150.0, "elevation": -30.0, "lookat": (1.3, 0.75, 0.45)}


def fetch_assets_dir() -> str:
    import contextlib
    import io
    with contextlib.redirect_stderr(io.StringIO()):     # its import prints a notice about Adroit envs
        import gymnasium_robotics
    return os.path.join(os.path.dirname(gymnasium_robotics.__file__), "envs", "assets", "fetch")


def build_model(n_blocks: int) -> mujoco.MjModel:
    """FetchPickAndPlace's model with its block replaced by n_blocks blocks and as many targets."""
    spec = mujoco.MjSpec.from_file(os.path.join(fetch_assets_dir(), "pick_and_place.xml"))
    spec.delete(spec.body("object0"))
    spec.delete(spec.site("target0"))
    for i in range(n_blocks):
        # parked off the table, in a row, until the first reset places them
        body = spec.worldbody.add_body(name=f"object{i}", pos=[0.1 * i, 0.0, BLOCK_HALF])
        body.add_freejoint(name=f"object{i}:joint")
        body.add_geom(name=f"object{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[BLOCK_HALF] * 3, mass=2.0,
                      condim=3, rgba=BLOCK_COLOURS[i])
        body.add_site(name=f"object{i}", pos=[0, 0, 0], size=[0.02] * 3, rgba=[1, 0, 0, 0])
        spec.worldbody.add_site(name=f"target{i}", pos=[0, 0, 0], size=[0.02] * 3,
                                type=mujoco.mjtGeom.mjGEOM_SPHERE, rgba=list(BLOCK_COLOURS[i][:3]) + [0.5])
    return spec.compile()


class FetchStackEnv(gym.Env):
    """Stack n_blocks blocks into a tower at a random place on the table."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, n_blocks: int = 2, reward_type: str = "sparse", render_mode: str | None = None,
                 width: int = 480, height: int = 480):
        if not 1 <= n_blocks <= MAX_BLOCKS:
            raise ValueError(f"n_blocks must be in 1..{MAX_BLOCKS}, got {n_blocks}")
        if reward_type not in ("sparse", "step"):
            raise ValueError(f"reward_type must be sparse or step, got {reward_type!r}")
        self.n_blocks, self.reward_type, self.render_mode = n_blocks, reward_type, render_mode
        # the most negative reward of one step; a learner bounds its returns by it (envs.min_reward)
        self.min_reward = -1.0 if reward_type == "sparse" else -float(n_blocks)
        self.distance_threshold = DISTANCE_THRESHOLD
        self.n_substeps = N_SUBSTEPS
        self.model = build_model(n_blocks)
        self.data = mujoco.MjData(self.model)
        self.width, self.height = width, height
        self._renderer = None
        self._cache_addresses()
        self._env_setup()
        self.goal = np.zeros(3 * n_blocks)
        obs = self._get_obs()
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        self.observation_space = spaces.Dict({"observation": box(obs["observation"].size),
                                              "achieved_goal": box(3 * n_blocks), "desired_goal": box(3 * n_blocks)})
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)

    # -- set-up ---------------------------------------------------------------------------------

    def _cache_addresses(self):
        m = self.model
        site = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)      # noqa: E731
        joint = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)    # noqa: E731
        self._grip_site = site("robot0:grip")
        self._block_sites = np.array([site(f"object{i}") for i in range(self.n_blocks)])
        self._target_sites = np.array([site(f"target{i}") for i in range(self.n_blocks)])
        block_joints = [joint(f"object{i}:joint") for i in range(self.n_blocks)]
        self._block_qpos = np.array([m.jnt_qposadr[j] for j in block_joints])
        self._block_qvel = np.array([m.jnt_dofadr[j] for j in block_joints])
        # in model order, as gymnasium-robotics' robot_get_obs reads them
        fingers = sorted([joint("robot0:l_gripper_finger_joint"), joint("robot0:r_gripper_finger_joint")])
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_qvel = np.array([m.jnt_dofadr[j] for j in fingers])
        self._actuated_qpos = m.jnt_qposadr[m.actuator_trnid[:, 0]]     # the two finger actuators' joints
        self._gripper_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot0:gripper_link")
        self.dt = N_SUBSTEPS * m.opt.timestep
        self._vel = np.zeros(6)

    def _env_setup(self):
        """As FetchPickAndPlace: robot at its start, gripper moved above the table and settled."""
        from gymnasium_robotics.utils import mujoco_utils
        m, d = self.model, self.data
        for name, value in INITIAL_QPOS.items():
            mujoco_utils.set_joint_qpos(m, d, name, value)
        mujoco_utils.reset_mocap_welds(m, d)
        mujoco.mj_forward(m, d)
        d.mocap_pos[0] = GRIPPER_START_OFFSET + d.site_xpos[self._grip_site]
        d.mocap_quat[0] = GRIPPER_DOWN
        for _ in range(10):
            mujoco.mj_step(m, d, nstep=N_SUBSTEPS)
        self.initial_gripper_xpos = d.site_xpos[self._grip_site].copy()
        self.initial_qpos, self.initial_qvel = d.qpos.copy(), d.qvel.copy()
        self.initial_mocap = d.mocap_pos.copy(), d.mocap_quat.copy()
        table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "table0")
        table_top = m.body_pos[table][2] + m.geom_size[m.body_geomadr[table]][2]
        self.height_offset = table_top + BLOCK_HALF          # a block's centre when it rests on the table

    # -- goal env API -----------------------------------------------------------------------------

    def blocks_at_target(self, achieved_goal, desired_goal) -> np.ndarray:
        """(..., N) booleans: block i within distance_threshold of target i."""
        diff = (np.asarray(achieved_goal) - np.asarray(desired_goal)).reshape(*np.shape(achieved_goal)[:-1], -1, 3)
        return np.sqrt(np.square(diff).sum(-1)) < self.distance_threshold

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        at = self.blocks_at_target(achieved_goal, desired_goal)
        if self.reward_type == "sparse":
            return -(~at.all(-1)).astype(np.float32)
        return -(~at).sum(-1).astype(np.float32)

    def _is_success(self, achieved_goal, desired_goal) -> float:
        return float(self.blocks_at_target(achieved_goal, desired_goal).all())

    # -- simulation -------------------------------------------------------------------------------

    def _get_obs(self) -> dict:
        d, dt = self.data, self.dt
        grip_pos = d.site_xpos[self._grip_site].copy()
        grip_velp = self._site_velocity(self._grip_site)[3:] * dt
        block_pos = d.site_xpos[self._block_sites]                               # (N, 3)
        from gymnasium_robotics.utils.rotations import mat2euler
        block_rot = mat2euler(d.site_xmat[self._block_sites].reshape(-1, 3, 3))  # (N, 3)
        vel = np.array([self._site_velocity(s) for s in self._block_sites])      # (N, 6): rot, lin
        block_velp = vel[:, 3:] * dt - grip_velp
        block_velr = vel[:, :3] * dt
        obs = np.concatenate([grip_pos, block_pos.ravel(), (block_pos - grip_pos).ravel(),
                              d.qpos[self._finger_qpos], block_rot.ravel(), block_velp.ravel(),
                              block_velr.ravel(), grip_velp, d.qvel[self._finger_qvel] * dt])
        return {"observation": obs, "achieved_goal": block_pos.ravel().copy(), "desired_goal": self.goal.copy()}

    def _site_velocity(self, site_id: int) -> np.ndarray:
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, site_id, self._vel, 0)
        return self._vel.copy()

    def _sample_start(self) -> np.ndarray:
        """Block x, y positions that overlap neither each other, the tower's base nor the gripper."""
        g0 = self.initial_gripper_xpos[:2]
        while True:
            placed = [self.goal[:2]]
            for _ in range(self.n_blocks):
                for _attempt in range(100):
                    xy = g0 + self.np_random.uniform(-OBJ_RANGE, OBJ_RANGE, size=2)
                    if (np.linalg.norm(xy - g0) >= MIN_GRIPPER_DISTANCE
                            and min(np.linalg.norm(xy - p) for p in placed) >= MIN_SEPARATION):
                        placed.append(xy)
                        break
                else:
                    break                                    # no room left: start again
            if len(placed) == self.n_blocks + 1:
                return np.array(placed[1:])

    def _sample_goal(self) -> np.ndarray:
        base = self.initial_gripper_xpos[:2] + self.np_random.uniform(-TARGET_RANGE, TARGET_RANGE, size=2)
        levels = self.height_offset + 2 * BLOCK_HALF * np.arange(self.n_blocks)
        return np.column_stack([np.tile(base, (self.n_blocks, 1)), levels]).ravel()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = self.initial_qpos, self.initial_qvel
        d.mocap_pos[:], d.mocap_quat[:] = self.initial_mocap
        self.goal = self._sample_goal()
        for i, xy in enumerate(self._sample_start()):
            a = self._block_qpos[i]
            d.qpos[a:a + 7] = [xy[0], xy[1], self.height_offset, 1.0, 0.0, 0.0, 0.0]   # yaw at identity
        mujoco.mj_forward(m, d)
        return self._get_obs(), {}

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        m, d = self.model, self.data
        # as every Fetch task: finger targets relative to where the fingers are, and the mocap body
        # (welded to the gripper) moved by at most 5 cm from the gripper, pointing down
        d.ctrl[:] = d.qpos[self._actuated_qpos] + action[3]
        d.mocap_pos[0] = d.xpos[self._gripper_body] + action[:3] * 0.05
        d.mocap_quat[0] = d.xquat[self._gripper_body] + GRIPPER_DOWN
        mujoco.mj_step(m, d, nstep=N_SUBSTEPS)
        # positions and velocities of the state reached (mj_step leaves them one substep behind); the
        # rest of mj_forward (collisions, constraint forces) is not needed: the next mj_step redoes it
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        obs = self._get_obs()
        at = self.blocks_at_target(obs["achieved_goal"], self.goal)      # once: reward and info share it
        n_at = int(at.sum())
        info = {"is_success": float(n_at == self.n_blocks), "blocks_at_target": n_at}
        reward = (-float(n_at < self.n_blocks)) if self.reward_type == "sparse" else float(n_at - self.n_blocks)
        return obs, reward, False, False, info

    def render(self):
        # world-body sites are static: MuJoCo never recomputes their positions, so place them directly
        self.data.site_xpos[self._target_sites] = self.goal.reshape(-1, 3)
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            self._camera = mujoco.MjvCamera()
            for k, v in DEFAULT_CAMERA.items():
                setattr(self._camera, k, v) if k != "lookat" else self._camera.lookat.__setitem__(slice(None), v)
        self._renderer.update_scene(self.data, self._camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


for _n in range(1, MAX_BLOCKS + 1):
    if f"FetchStack{_n}-v0" not in gym.registry:
        # the entry point by name, not the class: an env spec must be JSON (Minari stores it with a dataset)
        gym.register(f"FetchStack{_n}-v0", entry_point="fetch_stack:FetchStackEnv", kwargs={"n_blocks": _n},
                     max_episode_steps=STEPS_PER_BLOCK * _n)
