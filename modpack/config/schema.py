"""Typed schemas for every Hydra config group.

Each YAML file under `conf/<group>/` names its schema in its defaults list
(`- /schema/<group>@_here_`), so a typo, a wrong type or a missing value fails at compose
time. A module's schema lives with the module (`modpack/modules/<name>/config.py`). Every field carries a comment with its unit and valid range; `modpack.config.validate`
checks the ranges that a type alone cannot express.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from omegaconf import MISSING


# --------------------------------------------------------------------------- robot
@dataclass
class GripperConfig:
    joint: str = MISSING  # name of the gripper in state/command streams and the action layout
    lower: float = 0.0  # m, fully closed finger opening; >= 0
    upper: float = 0.08  # m, fully open finger opening; > lower
    max_velocity: float = 0.2  # m/s, opening speed limit; > 0
    home: float = 0.04  # m, opening at start; in [lower, upper]


@dataclass
class JointGroupConfig:
    urdf: str = MISSING  # asset reference of the URDF holding the joints (package://, modpack://, or a path)
    joints: List[str] = MISSING  # URDF joint names in command order; each revolute or prismatic
    ee_frame: Optional[str] = None  # URDF frame at the end effector (for FK and wrench); null if none
    mount_xyz: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m, URDF root in the base frame; 3 values, each in [-10, 10]
    mount_rpy: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # rad, URDF root orientation (roll, pitch, yaw) in the base frame; 3 values in [-pi, pi]
    lower: Optional[List[float]] = None  # rad, per-joint limits that narrow the URDF's (never widen), one per joint, inside the URDF's (checked when the model loads); null keeps the URDF's
    upper: Optional[List[float]] = None  # rad, as `lower`; each > lower
    max_velocity: List[float] = MISSING  # rad/s per joint, tracking speed limit; (0, 20]
    max_acceleration: List[float] = MISSING  # rad/s^2 per joint, tracking acceleration limit; (0, 200]
    home: List[float] = MISSING  # rad per joint, pose at start; inside the URDF's limits (checked when the model loads) and each in [lower, upper] where those are set
    gripper: Optional[GripperConfig] = None  # the group's gripper, if it has one
    wrench_sensor: bool = False  # the follower measures an end-effector wrench for this group (F/T sensor)


@dataclass
class BaseConfig:
    max_linear_velocity: float = 0.5  # m/s, holonomic base speed limit in x and y; (0, 3]
    max_angular_velocity: float = 1.0  # rad/s, yaw rate limit; (0, 6]
    max_linear_acceleration: float = 1.0  # m/s^2; (0, 10]
    max_angular_acceleration: float = 2.0  # rad/s^2; (0, 20]
    max_target_distance: float = 1.0  # m, an absolute target farther than this from the base is clamped to it; (0, 10]
    home: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # (m, m, rad) start pose x, y, yaw in the odometry frame; 3 finite values, the yaw within +-pi


@dataclass
class CameraConfig:
    width: int = 640  # px; [16, 4096]
    height: int = 480  # px; [16, 4096]
    rate_hz: float = 30.0  # Hz, frame rate; (0, 120]
    depth: bool = False  # the camera also gives depth (RGB-D)
    mount: str = "base"  # joint group whose end effector carries the camera, or "base"


@dataclass
class VirtualContactConfig:
    group: str = MISSING  # joint group whose end effector touches the contact
    kind: str = "spring_plane"  # contact model; only "spring_plane" for now
    point: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # m, a point on the plane, base frame; 3 values, each in [-10, 10]
    normal: List[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])  # unit vector into free space, base frame; 3 values, nonzero (normalised on load)
    stiffness: float = 2000.0  # N/m, spring constant of the surface; [0, 1e5]
    damping: float = 20.0  # N s/m, damping of the surface; [0, 1e4]


@dataclass
class ActionSegmentConfig:
    name: str = MISSING  # segment name in the action/observation vector
    source: str = MISSING  # what fills it: "base", a joint group name, "<group>.gripper" or "head_pose"
    representation: str = MISSING  # one of: se2 (x, y, yaw), joints, gripper, xyz_rot6d (3 + 6), pitch_yaw
    dim: int = MISSING  # number of values; must match the representation and source


@dataclass
class BridgeConfig:
    backend: str = "sim_kinematic"  # follower backend registered under modpack.followers (sim_kinematic, ...)
    rate_hz: float = 500.0  # Hz, bridge control loop (commands in, state out); [50, 2000]
    state_rate_hz: float = 100.0  # Hz, joint/base/wrench state publication; (0, rate_hz]
    max_lead: float = 0.1  # s, how far a setpoint may run ahead of the measured state, in time at maximum velocity; [0.001, 0.5]
    # (max_lead bounds the error a blocked follower's servo sees; it must exceed the follower's
    # tracking lag at full speed, 10-50 ms for a position servo, or the follower crawls)
    remote: bool = False  # the bridge runs on the robot's own machine (`modpack bridge`); teleop does not start it


@dataclass
class RobotConfig:
    name: str = MISSING  # robot name; also the bus namespace modpack/<name>/...
    description: str = ""  # one line for humans
    groups: Dict[str, JointGroupConfig] = field(default_factory=dict)  # joint groups by name (left_arm, right_arm, neck, torso, ...)
    base: Optional[BaseConfig] = None  # the holonomic base; null for a fixed robot
    cameras: Dict[str, CameraConfig] = field(default_factory=dict)  # cameras by name
    contacts: List[VirtualContactConfig] = field(default_factory=list)  # virtual contacts of the simulated follower
    action: List[ActionSegmentConfig] = field(default_factory=list)  # action vector layout, in order
    bridge: BridgeConfig = field(default_factory=BridgeConfig)  # robot-side bridge
    head_group: Optional[str] = None  # joint group that moves the head camera (the neck); null if none
    default_leader_arm: Optional[str] = None  # leader_arm option used when none is given on the command line


# --------------------------------------------------------------------------- leader arm
@dataclass
class PrintConfig:
    material: str = "PLA"  # filament name, for the report
    density: float = 1240.0  # kg/m^3, filament density (PLA 1240); (0, 10000]
    infill: float = 0.15  # fraction of the interior that is printed (paper: 15 % gyroid); [0, 1]
    wall_count: int = 2  # perimeters around each printed part (paper: 2); [0, 20]
    line_width: float = 0.0004  # m, extrusion width of one wall (0.4 mm nozzle); (0, 0.002]
    link_width: float = 0.04  # m, side of the square cross-section of a printed link; (0, 0.2]


@dataclass
class LeaderGeneratorConfig:
    source_group: str = "right_arm"  # follower joint group the leader replicates (both arms share one design)
    chain: Optional[str] = None  # "root_link:tip_link" in the URDF; null takes the source group's chain
    scale: float = 1.0  # unitless, length scale of the replica; (0, 2]
    safety_margin: float = 1.5  # stall torque must be at least this times the worst-case static torque; [1, 10]
    passive_joints: List[int] = field(default_factory=list)  # 1-based joints left unactuated (still sensed by a servo); each in [1, leader_arm.dof]
    haptic_torque: List[float] = field(default_factory=list)  # N m per joint of extra force-feedback headroom; [0, 10]; empty = none
    servo_candidates: List[str] = field(default_factory=lambda: ["XL330-M288-T", "XL430-W250-T", "XM430-W350-T", "XM540-W270-T"])  # catalog models to choose from
    gripper_servo: str = "XL330-M288-T"  # catalog model of the gripper trigger servo
    supply_voltage: float = 12.0  # V, servo supply; [5, 14.8]
    workspace_samples: int = 20000  # configurations sampled for the worst-case gravity torque; [100, 1e7]
    seed: int = 0  # random seed of the workspace sampling; >= 0
    refine_starts: int = 3  # best samples per joint refined by gradient ascent to the true worst case; [0, 100]
    allow_separate_rail: bool = True  # a servo whose input range excludes supply_voltage runs at its rated voltage on its own rail (e.g. 5 V XL330); false rules it out
    gripper_current_limit: float = 100.0  # mA, current cap of the gripper trigger (current-based position mode); [0, 5000]; 0 leaves it passive
    min_current_limit: float = 50.0  # mA, floor of an actuated joint's current limit (room for damping where gravity needs little); [0, 5000]
    print: PrintConfig = field(default_factory=PrintConfig)  # how the links are printed


@dataclass
class LeaderArmConfig:
    name: str = MISSING  # leader arm name; its files are in leader_arms/<name>/
    path: str = MISSING  # asset reference of the generated folder (leader_arms://<name>)
    follower: str = MISSING  # robot option this leader arm replicates
    dof: int = MISSING  # joints per arm, gripper excluded; [1, 10]
    arms: List[str] = field(default_factory=lambda: ["left_arm", "right_arm"])  # follower joint groups driven, one leader each
    ports: Dict[str, Optional[str]] = field(default_factory=dict)  # serial port per arm (e.g. left_arm: /dev/ttyUSB0); null: not set (no default); unused by the emulator
    baudrate: int = 4_000_000  # bit/s on the Dynamixel bus; one of 57600, 115200, 1000000, 2000000, 3000000, 4000000
    backend: str = "auto"  # "auto": the real servos with operator=hardware, the emulator with operator=scripted; or "sim" (Protocol 2.0 emulator on a pseudo-terminal) / "dynamixel" (real servos) to choose
    generator: LeaderGeneratorConfig = field(default_factory=LeaderGeneratorConfig)  # how `modpack leader generate` builds it


# --------------------------------------------------------------------------- gains
@dataclass
class JointGainsTable:
    current_limit_ma: List[Optional[float]] = MISSING  # mA per joint (+ gripper last), gravity-compensation current clip; null = passive joint; [0, 5000]
    contact_current_limit_ma: List[Optional[float]] = field(default_factory=list)  # mA per joint, extra budget for haptic torque; null = none; [0, 5000]
    damping: List[Optional[float]] = field(default_factory=list)  # N m s/rad per joint, damping gain K_d; null = none; [0, 5]


@dataclass
class GainsConfig:
    name: str = MISSING  # gains preset name
    gravity_scale: float = 1.0  # unitless, scale on the filtered gravity torque; [0, 1.5]
    ema_alpha: float = 0.9  # unitless smoothing factor of the two cascaded EMA filters; [0, 1)
    haptic_gain: float = 1.0  # unitless k_c in tau_c = k_c J^T F_ee; [0, 5]
    haptic_rate_limit: float = 50.0  # N m/s, slew limit on the haptic torque; (0, 1000]
    haptic_arm_scale: Dict[str, float] = field(default_factory=lambda: {"left_arm": 0.8, "right_arm": 1.0})  # unitless per-arm haptic scale; [0, 2]
    leader_arms: Dict[str, JointGainsTable] = field(default_factory=dict)  # per-joint tables by leader arm name


# --------------------------------------------------------------------------- task / policy
@dataclass
class TaskConfig:
    name: str = MISSING  # task name
    description: str = ""  # one line for humans
    cameras: List[str] = field(default_factory=list)  # robot cameras used as policy inputs
    use_torque: bool = False  # include arm joint torques as policy inputs
    obs_rate_hz: float = 10.0  # Hz, head-camera rate the data is synchronised to; (0, 60]
    max_episode_s: float = 120.0  # s, an episode longer than this is cut; (0, 3600]
    execute: Optional[int] = None  # actions of each predicted chunk `modpack deploy` executes before the next chunk (paper: cloth 8, box 16); null: policy.n_action_steps; [1, 256]
    sim: Dict[str, Any] = field(default_factory=dict)  # the simulated scene's settings, typed by the task class's Params (modpack/tasks/<name>.py): object ranges, furniture sizes


@dataclass
class PolicyConfig:
    name: str = MISSING  # policy name
    horizon: int = 16  # actions per predicted chunk (at task.obs_rate_hz); [1, 256]
    n_action_steps: int = 8  # actions executed from each chunk; [1, horizon]
    n_obs_steps: int = 2  # observation frames of history (at task.obs_rate_hz); [1, 16]
    base_anchor: str = "state"  # the pose a relative base action is taken from: state (the base pose measured at the observation, the paper's) or command (the base target commanded at the observation, so the base's own tracking error does not add up from chunk to chunk; the measured pose before the first command); state|command
    num_train_timesteps: int = 100  # DDPM diffusion steps at training; [1, 10000]
    num_inference_steps: int = 16  # DDIM denoising steps per chunk at inference; [1, num_train_timesteps]
    vision_encoder: str = "auto"  # image encoder: vit_tiny, vit_small, vit_base, clip_vit_b16 (ViT-B/16 as CLIP's image tower), or auto: clip_vit_b16 where CUDA is present, vit_tiny on the CPU
    image_size: Optional[int] = None  # px, square side every image is resized to before the encoder; a multiple of 16; null: 224 for clip_vit_b16/vit_base, 96 otherwise (the CPU default); [32, 1024]
    encoder_layers: Optional[int] = None  # ViT blocks used: the first N of the named size (pretrained weights load into them); fewer is faster on a CPU; null: all, except 6 where auto picks vit_tiny on the CPU; [1, 48]
    encoder_weights: Optional[str] = None  # pretrained encoder weights: a file (.safetensors, .pt, .pth, .bin: a timm or modpack ViT state dict), or hub:<repo> read from the local Hugging Face cache (never downloaded), e.g. hub:timm/vit_base_patch16_clip_224.openai; null: random initialisation
    use_depth: bool = True  # a camera with robot.cameras.<name>.depth gives a second image input, its depth repeated over three channels
    depth_max: float = 4.0  # m, depth mapped to [0, 1] over [0, depth_max] before the encoder; (0, 100]
    torque_history: int = 32  # joint-effort samples per arm in the torque input (task.use_torque); [2, 1024]
    torque_rate_hz: float = 50.0  # Hz, rate the torque history is sampled at (the nearest preceding effort sample); (0, 1000]
    torque_channels: int = 64  # channels of the causal 1-D convolutions over the torque history; [4, 1024]
    n_layer: int = 3  # DiT blocks (self-attention, cross-attention to the observation tokens, MLP); [1, 64]
    n_head: int = 4  # attention heads; [1, 64]
    n_emb: int = 128  # DiT embedding width, a multiple of n_head; [16, 4096]
    dropout: float = 0.0  # dropout in the DiT blocks; [0, 0.9]
    lr: float = 1e-4  # peak learning rate (AdamW); (0, 1]
    weight_decay: float = 1e-3  # AdamW weight decay; [0, 1]
    warmup_steps: int = 500  # learning-rate warm-up steps before the cosine decay; [0, 1000000]
    batch_size: int = 64  # samples per optimiser step, summed over all processes under torchrun; [1, 4096]
    epochs: int = 300  # passes over the training episodes; [1, 100000]
    max_steps: Optional[int] = None  # stop after this many optimiser steps in all (a short run or a test); null: epochs decide; [1, 100000000]
    ema_decay: float = 0.999  # decay of the EMA weights that are validated, saved and deployed; [0, 1)
    grad_clip: float = 1.0  # global gradient-norm clip; (0, 1000]
    val_fraction: float = 0.1  # share of episodes held out for validation (at least one when there are two or more); [0, 0.9]
    outcomes: List[str] = field(default_factory=lambda: ["success"])  # episode outcomes trained on (success, failure, or none for unlabelled)
    workers: Optional[int] = None  # DataLoader worker processes that decode and augment images; null: the CPU count minus one (at most 8); [0, 64]
    augment: bool = True  # random crop (90 % of the side) and brightness/contrast jitter of training images
    seed: int = 0  # seed of the split, the sample order, the noise and the augmentation; [0, 4294967295]
    checkpoint_every: int = 1  # epochs between checkpoints (the last epoch is always written); [1, 100000]


@dataclass
class TrainConfig:
    dataset: Optional[str] = None  # the dataset folder; null: the task's dataset under record.root
    out: Optional[str] = None  # the run's folder (checkpoints, TensorBoard logs); null: $XDG_DATA_HOME/modpack/runs/<task>-<policy>
    amp: bool = True  # bfloat16 autocast on CUDA (ignored on the CPU)
    log_every: int = 10  # optimiser steps between TensorBoard scalars; [1, 100000]


# --------------------------------------------------------------------------- record
@dataclass
class DeployConfig:
    checkpoint: Optional[str] = None  # the policy checkpoint (a latest.pt, or a run folder holding one); `modpack deploy checkpoint=PATH` sets it
    execute: Optional[int] = None  # actions executed from each chunk before the next one plays; null: task.execute, else policy.n_action_steps; [1, 256]
    command_rate_hz: float = 100.0  # Hz, rate the chunk's actions are interpolated to and sent on cmd/*; [1, 1000]
    blend_s: float = 0.1  # s, a new chunk takes over from the playing one by a linear blend this long; [0, 2]
    ramp_speed: float = 0.3  # rad/s (m/s for the base), the safe start moves from the measured pose to the first action at most this fast; (0, 3]
    min_ramp_s: float = 0.5  # s, the shortest safe-start ramp; [0, 30]
    max_observation_age: float = 1.0  # s, an observed stream older than this stops the episode (the robot holds); (0, 60]
    latency_margin: float = 0.05  # s, the next chunk is asked for this long before the playing one would run out, beyond the measured inference time; [0, 10]
    torch_threads: int = 1  # torch CPU threads of the policy process (small models run faster on one; the bridge keeps a core); [1, 64]
    stop_on_success: bool = True  # in simulation, an unattended episode ends as soon as the task's success check holds for settle_s
    settle_s: float = 1.0  # s the success check must hold before an episode ends on it; [0, 60]
    rollouts: Optional[str] = None  # dataset name the rollouts are recorded into, under record.root; null: <task>_rollouts
    out: Optional[str] = None  # folder of the evaluation (evaluation.json, success.png); null: <the checkpoint's folder>/eval
    seed: int = 0  # seed of the DDIM noise of each chunk (with the episode and chunk number); [0, 4294967295]
    replay_base: str = "observed"  # --replay only: the base target from the recorded relative action and the pose observed now (observed: as a policy acts) or the recorded odometry-frame target itself (recorded: no re-anchoring, the robot's own base tracking error does not add up); observed|recorded
    policy_process: str = "modpack.deploy.policy_process:PolicyProcess"  # "package.module:Class" of the process that turns observations into chunks (a PolicyProcess subclass: another model, or a test double)


@dataclass
class RecordConfig:
    root: Optional[str] = None  # folder that holds one dataset folder per task; null: $XDG_DATA_HOME/modpack/datasets (~/.local/share/modpack/datasets)
    image_codec: str = "jpeg"  # RGB frames: jpeg (imagecodecs, lossy), jpegxl (lossy, smaller, ~10x slower), png (lossless); depth is always lossless (zstd)
    image_quality: int = 95  # codec quality; [1, 100] (jpeg/jpegxl); ignored by png
    flush_interval: float = 1.0  # s, a writer flushes its buffered rows at least this often: what a crash loses (plus the flush in progress); (0, 60]
    min_free_gb: float = 2.0  # GB, below this much free space on the dataset's disk an episode is closed and no new one starts; [0, 1e6]
    camera_writers: int = 1  # writer processes for the cameras (the other streams get one of their own); [1, 16]
    shard_seconds: float = 10.0  # s of a joint/wrench/pose stream per shard file (fewer files; each flush rewrites the current shard; camera shards hold one flush interval); [1, 600]
    stall_timeout: float = 0.5  # s, a stream silent this long during an episode is marked stalled in its health; (0, 60]
    fsync: bool = True  # fsync each flushed shard and its metadata, so a power cut loses at most one flush interval
    write_pipeline: str = "zarrs"  # zarr codec pipeline the writers encode every array with but RGB frames (joints, poses, wrenches, depth, stamps): zarrs (Rust, about a fifth of the CPU time) or zarr (zarr-python's own); RGB frames always go through zarr-python's (our image codecs are Python); the files are plain zarr v3 either way
    unattended_outcome: str = "success"  # outcome given to episodes recorded with `episodes=N` (no operator): success, failure
    settle_time: float = 1.0  # s, unattended runs wait this long after start-up before the first episode; [0, 60]
    reset_settle_tolerance: float = 0.05  # rad, in simulation an episode opens after a reset only once every commanded joint (and the base, m and rad) is this close to its command (the follower is back with the operator's devices); [0.001, 1]
    reset_settle_timeout: float = 20.0  # s the wait for that may last before the episode opens anyway (and says so); 0: no wait; [0, 600]
    close_timeout: float = 10.0  # s a writer may go without progress (a zarr write finished, or its writing threads running or waiting for a CPU) while it closes an episode before the recorder gives up on it; one still writing is waited for; (0, 600]
    stop_on_success: bool = True  # in simulation, an unattended episode (episodes=N) ends once the task's success check has held for success_hold s, so a demonstration has no idle tail
    success_hold: float = 2.0  # s the success check must hold before an unattended episode ends on it; [0, 60]
    stop_limit: float = 600.0  # s the longest a stop (Ctrl-C, the end of the run) waits for the writers and the recorder to write what they hold while they still make progress, and the longest the recorder waits for busy writers to close an episode; then they are killed (or given up on) and the episode is left to recovery; [close_timeout, 3600]


# --------------------------------------------------------------------------- operator
@dataclass
class ScriptedOperatorConfig:
    rate_hz: float = 100.0  # Hz, rate the scripted inputs are produced at; [1, 2000]
    arm_amplitude: float = 0.25  # rad, amplitude of the scripted joint sweep; [0, 1.5]
    arm_period: float = 4.0  # s, period of the joint sweep; (0, 120]
    base_side: float = 0.5  # m, side of the square the scripted walk traces; [0, 10]
    base_speed: float = 0.2  # m/s, walking speed along the square; (0, 2]
    head_amplitude: float = 0.3  # rad, amplitude of the scripted head turn; [0, 1.5]
    head_period: float = 6.0  # s, period of the head turn; (0, 120]
    seed: int = 0  # random seed of the script; >= 0
    # With a simulated task whose class names an expert plan, and the device modules that plan
    # moves enabled (cloth: arms, base, head), the scripted operator is that task's expert: it
    # moves the emulated devices to solve the task. false: always the sweeps above.
    expert: bool = True
    expert_rate_hz: float = 50.0  # Hz, rate the expert sends device targets at; [1, 500]


@dataclass
class OperatorConfig:
    kind: str = MISSING  # "scripted" (simulated operator) or "hardware" (leader arms, phone, headset)
    scripted: Optional[ScriptedOperatorConfig] = None  # used when kind is scripted


# --------------------------------------------------------------------------- bus
@dataclass
class BusTlsConfig:
    """Mutual TLS on every link when all three are set; none set: plain tcp."""

    ca: Optional[str] = None  # path of the CA certificate (PEM) every machine on the bus trusts (`modpack bus certs` makes it)
    cert: Optional[str] = None  # path of this machine's certificate (PEM), signed by that CA; its common name is the machine's name
    key: Optional[str] = None  # path of this machine's private key (PEM)


@dataclass
class BusConfig:
    mode: str = "peer"  # zenoh mode: peer or client (client needs a router in `connect`)
    listen: List[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])  # zenoh endpoints the supervisor listens on; port 0 picks a free one
    connect: List[str] = field(default_factory=list)  # extra endpoints to connect to, e.g. tcp/192.168.1.20:7447 (robot PC or router)
    namespace: str = "modpack"  # first part of every key expression: <namespace>/<robot>/<stream>
    shared_memory: bool = True  # send large payloads through zenoh shared memory when both ends are on one machine
    shm_pool_mb: int = 64  # MiB, shared-memory pool per publishing process; [4, 4096]
    shm_threshold: int = 65536  # bytes, payloads at least this large go through shared memory; [1024, 1e9]
    command_timeout: float = 0.1  # s, a command older than this makes the robot hold; (0, 5]
    ready_timeout: float = 60.0  # s, how long the supervisor waits for each process to set up once its turn comes; (0, 600]
    tls: BusTlsConfig = field(default_factory=BusTlsConfig)  # mutual TLS on every link (endpoints tls/host:port) once ca, cert and key are set; unset: plain tcp (one machine, or a trusted network)
    commanders: List[str] = field(default_factory=list)  # certificate common names allowed to publish cmd/* to this machine (zenoh access control; needs tls); empty: anyone on the bus may


# --------------------------------------------------------------------------- real time
@dataclass
class RealtimeConfig:
    cpu_wake_latency_us: Optional[int] = 0  # us, while a control loop (arms, bridge) runs, no CPU enters an idle state slower than this to leave (PM QoS, /dev/cpu_dma_latency; needs root or a udev rule, else the loop runs without it); 0 keeps idle CPUs polling (steadiest, more power); null asks nothing; [0, 100000]
    cpu_slice_us: Optional[int] = 100  # us, scheduler time slice a control loop's thread (and the leader emulator) asks for (sched_setattr, Linux 6.12+ EEVDF, no privilege needed): a short slice lets a waking loop preempt a busy process at once; null keeps the kernel's; [100, 100000]
    cpu_fifo_priority: Optional[int] = 50  # SCHED_FIFO priority of the thread of a control loop of real devices (a robot's bridge, the arms on real servos; one of a simulation or an emulator stays in the normal class, beside the processes it waits on) once its setup is done (needs root, CAP_SYS_NICE or an rtprio limit, else the loop runs in the normal class and the dashboard says so): it then runs as soon as it wakes, ahead of every normal process (a recorder's writers, a renderer); a loop that overruns 50 ticks in a row gives it back; null stays in the normal class; [1, 98]


# --------------------------------------------------------------------------- top level
@dataclass
class ModpackConfig:
    robot: RobotConfig = MISSING  # robot=arx5 | rby1m
    leader_arm: Optional[LeaderArmConfig] = None  # leader_arm=<generated arm>; defaults to the robot's
    modules: Dict[str, Any] = field(default_factory=dict)  # modules=[arms,base,head,haptics]; each typed by its own schema (modpack/modules/<name>/config.py)
    gains: GainsConfig = MISSING  # gains=paper | soft
    task: Optional[TaskConfig] = None  # task=cloth | box
    record: Optional[RecordConfig] = None  # record=default: where and how `modpack record` writes episodes
    policy: Optional[PolicyConfig] = None  # policy=diffusion
    train: TrainConfig = field(default_factory=TrainConfig)  # `modpack train`: dataset, run folder, device, resume
    deploy: DeployConfig = field(default_factory=DeployConfig)  # `modpack deploy`: checkpoint, chunk execution, safe start, evaluation
    operator: OperatorConfig = MISSING  # operator=hardware | scripted
    bus: BusConfig = MISSING  # bus=local
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)  # what control loops ask of the operating system
    duration: Optional[float] = None  # s, stop the stage after this long; null runs until Ctrl-C; (0, 86400]; `modpack record episodes=N`: each episode's length
    episodes: Optional[int] = None  # `modpack record` / `deploy`: record this many episodes unattended, then stop; null: the operator starts and stops them; [1, 100000]
    dashboard: bool = True  # show the live dashboard while running
    device: str = "auto"  # `modpack train` / `deploy`: torch device: auto (cuda when present, else cpu), cpu, cuda, cuda:N
    resume: bool = False  # `modpack train`: continue from the run folder's latest.pt (the policy, robot and action layout must match)
    extras: Dict[str, Any] = field(default_factory=dict)  # free-form settings of third-party modules
