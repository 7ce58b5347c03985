"""What physical validity measures against, and the records it accumulates (mgtorch/datagen/validity.py measures).

Limits: the Franka Emika Panda's datasheet (joint speeds and torques), a tolerance past a joint's stop, and the
largest force an arm may press into the table with. A record (`PhysicalValidity`) holds sums and maxima over
physics steps, per joint and per arm, and merges with another: demos measured in different processes, or before
a resume, combine into what measuring them together gives. `report` is what stats.json and the command line show.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mgtorch.envs.base import ARM_JOINTS

# Franka Emika Panda datasheet, joints 1-7
SPEED_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)  # rad/s
TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # N m
LIMIT_TOLERANCE = 1e-3  # rad past a joint's range that counts a step as violating it
# N: the largest total normal force the robot may press into the table with (summed over one physics step's
# robot-table contacts). A pad jammed against the table harder than this is a collision a real arm's contact
# reflex stops, not part of a demonstration
TABLE_FORCE_LIMIT = 100.0
ROBOT_BODIES = ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "left_finger",
                "right_finger")
TABLE_GEOM = "table"


@dataclass
class JointChannel:
    """One per-joint quantity over physics steps: its largest value per joint, and how many steps exceed a
    threshold (per joint, and on any joint). Lists in the record's `joints` order (empty until something was
    measured), so the record is plain JSON."""

    max_per_joint: list[float] = field(default_factory=list)
    over_per_joint: list[int] = field(default_factory=list)
    over_any: int = 0

    def merge(self, other: JointChannel) -> None:
        self.over_any += other.over_any
        if not self.max_per_joint:  # nothing measured here yet: the other's joints
            self.max_per_joint, self.over_per_joint = list(other.max_per_joint), list(other.over_per_joint)
        elif other.max_per_joint:
            self.over_per_joint = [a + b for a, b in zip(self.over_per_joint, other.over_per_joint, strict=True)]
            self.max_per_joint = [max(a, b) for a, b in zip(self.max_per_joint, other.max_per_joint, strict=True)]


CHANNELS = ("speed", "torque", "torque_with_gravity", "limit")
LIMIT_NAMES = {"speed": "speed", "torque": "torque", "limit": "joint_range"}  # channel -> limit it enforces


@dataclass
class ArmRecord:
    """One arm's part of a record: the steps in which any of its joints went over each channel's threshold, and
    its links and fingers against the table (deepest contact, largest normal force summed over one step's
    contacts, steps in contact)."""

    over_any: list[int] = field(default_factory=lambda: [0] * len(CHANNELS))  # in CHANNELS order
    table_penetration_max: float = 0.0  # m
    table_force_max: float = 0.0  # N
    table_contact_steps: int = 0

    def merge(self, other: ArmRecord) -> None:
        self.over_any = [a + b for a, b in zip(self.over_any, other.over_any, strict=True)]
        self.table_penetration_max = max(self.table_penetration_max, other.table_penetration_max)
        self.table_force_max = max(self.table_force_max, other.table_force_max)
        self.table_contact_steps += other.table_contact_steps


@dataclass
class PhysicalValidity:
    """Accumulated measurements of some demos; `merge` adds counts and takes the larger maxima, so demos measured
    in different processes or before a resume combine into what measuring them together gives.

    `joints` names the measured joints: `ARM_JOINTS` for the single-arm scene, `robot0_joint1` .. `robot1_joint7`
    for two arms; `arms` holds each arm's part (`robot0`, `robot1`), 7 joints each in `joints` order. The
    channels and the robot-table numbers are over every arm (a step counts once, whichever arm was over; the
    table force is the larger of the arms' sums)."""

    num_demos: int = 0
    num_steps: int = 0  # physics steps
    speed: JointChannel = field(default_factory=JointChannel)  # |qdot| / SPEED_LIMITS, threshold 1
    torque: JointChannel = field(default_factory=JointChannel)  # |qfrc_actuator + qfrc_applied| / TORQUE_LIMITS
    torque_with_gravity: JointChannel = field(default_factory=JointChannel)  # ... + gravity compensation
    limit: JointChannel = field(default_factory=JointChannel)  # rad past the range, threshold LIMIT_TOLERANCE
    penetration_max: float = 0.0  # m, -dist of the deepest contact
    penetration_max_geoms: list[str] = field(default_factory=list)  # its two geoms
    robot_table_penetration_max: float = 0.0  # m
    robot_table_force_max: float = 0.0  # N, normal force summed over one step's contacts of one arm with the table
    robot_table_contact_steps: int = 0  # steps in which any arm touched the table
    joints: list[str] = field(default_factory=list)
    arms: dict[str, ArmRecord] = field(default_factory=dict)

    def __post_init__(self) -> None:  # from a JSON record (progress.json)
        for name in CHANNELS:
            if isinstance(getattr(self, name), dict):
                setattr(self, name, JointChannel(**getattr(self, name)))
        self.arms = {k: ArmRecord(**v) if isinstance(v, dict) else v for k, v in self.arms.items()}
        if not self.joints and len(self.speed.max_per_joint) == len(ARM_JOINTS):  # a single-arm record of before
            self.joints = list(ARM_JOINTS)  # the per-arm part: its only arm is all of it
            self.arms = {"robot0": ArmRecord([getattr(self, c).over_any for c in CHANNELS],
                                             self.robot_table_penetration_max, self.robot_table_force_max,
                                             self.robot_table_contact_steps)}

    def limits_exceeded(self) -> list[str]:
        """Which limits the measured motion went past at some physics step: Franka's "speed", "torque" (the
        drive's, gravity compensation aside) and "joint_range" (more than LIMIT_TOLERANCE past a stop), and
        "table_force" (an arm pressing into the table with more than TABLE_FORCE_LIMIT). With two arms each is
        named with its arm: "robot1/table_force"."""
        exceeded = []
        for arm, rec in self.arms.items():
            prefix = f"{arm}/" if len(self.arms) > 1 else ""
            exceeded += [prefix + LIMIT_NAMES[c] for i, c in enumerate(CHANNELS) if c in LIMIT_NAMES
                         and rec.over_any[i] > 0]
            exceeded += [prefix + "table_force"] if rec.table_force_max > TABLE_FORCE_LIMIT else []
        return exceeded

    def merge(self, other: PhysicalValidity) -> None:
        if self.joints and other.joints and self.joints != other.joints:
            raise ValueError(f"records of different robots ({self.joints[:2]}... and {other.joints[:2]}...) "
                             "do not merge")
        self.joints = self.joints or list(other.joints)
        self.num_demos += other.num_demos
        self.num_steps += other.num_steps
        for name in CHANNELS:
            getattr(self, name).merge(getattr(other, name))
        if other.penetration_max > self.penetration_max:
            self.penetration_max, self.penetration_max_geoms = other.penetration_max, other.penetration_max_geoms
        self.robot_table_penetration_max = max(self.robot_table_penetration_max, other.robot_table_penetration_max)
        self.robot_table_force_max = max(self.robot_table_force_max, other.robot_table_force_max)
        self.robot_table_contact_steps += other.robot_table_contact_steps
        for arm, rec in other.arms.items():
            self.arms.setdefault(arm, ArmRecord()).merge(rec)

    def _joint_report(self, over_any: list[int], joints: slice, n: int) -> dict:
        """The channels' fractions and maxima over the joints `joints` (steps with one of them over: over_any)."""
        out: dict = {}
        for i, name in enumerate(CHANNELS[:3]):
            ch = getattr(self, name)
            out[f"{name}_over_fraction"] = over_any[i] / n
            out[f"{name}_ratio_max"] = max(ch.max_per_joint[joints], default=0.0)
            out[f"{name}_ratio_max_per_joint"] = ch.max_per_joint[joints]
            out[f"{name}_over_fraction_per_joint"] = [c / n for c in ch.over_per_joint[joints]]
        return out | {"limit_violation_max_rad": max(self.limit.max_per_joint[joints], default=0.0),
                      "limit_violation_fraction": over_any[3] / n,
                      "limit_violation_max_rad_per_joint": self.limit.max_per_joint[joints],
                      "limit_violation_fraction_per_joint": [c / n for c in self.limit.over_per_joint[joints]]}

    def report(self) -> dict:
        """The summary `stats.json` and the command line give: fractions of physics steps, maxima, the limits;
        with two arms, `arms` gives the same per arm."""
        n = max(self.num_steps, 1)
        out: dict = {"num_demos": self.num_demos, "num_physics_steps": self.num_steps, "joints": list(self.joints)}
        out |= self._joint_report([getattr(self, c).over_any for c in CHANNELS], slice(None), n)
        out |= {"penetration_max_m": self.penetration_max,
                "penetration_max_geoms": self.penetration_max_geoms,
                "robot_table_penetration_max_m": self.robot_table_penetration_max,
                "robot_table_force_max_n": self.robot_table_force_max,
                "robot_table_contact_fraction": self.robot_table_contact_steps / n}
        if len(self.arms) > 1:
            per = len(ARM_JOINTS)
            out["arms"] = {arm: {"joints": self.joints[a * per:(a + 1) * per],
                                 **self._joint_report(rec.over_any, slice(a * per, (a + 1) * per), n),
                                 "robot_table_penetration_max_m": rec.table_penetration_max,
                                 "robot_table_force_max_n": rec.table_force_max,
                                 "robot_table_contact_fraction": rec.table_contact_steps / n}
                           for a, (arm, rec) in enumerate(self.arms.items())}
        out["limits"] = {"speed_rad_s": list(SPEED_LIMITS), "torque_n_m": list(TORQUE_LIMITS),
                         "limit_tolerance_rad": LIMIT_TOLERANCE, "robot_table_force_n": TABLE_FORCE_LIMIT,
                         "torque": "qfrc_actuator + qfrc_applied",
                         "torque_with_gravity": "+ qfrc_gravcomp where it is not in qfrc_actuator"}
        return out
