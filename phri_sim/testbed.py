"""The testbed: the iiwa7 under admittance control at 500 Hz, its two F/T sensors, safety, and the recorder.

:class:`Testbed` builds the scene for a trial's :class:`~phri_sim.scene.SceneConditions`, tares the sensors at rest
and then advances one 2 ms control step per :meth:`Testbed.step`, given the hand force the human applies. Each step:

1. MuJoCo's position/velocity stages for the current state (fresh kinematics and tip velocity V);
2. both sensor readings (noise, offset), payload compensation in the world frame and low-pass: the measured F_h
   (handle sensor) and F_env (tool sensor), F_int = F_h + F_env, which are recorded; the admittance uses them
   through a small deadband;
3. the admittance of eq. (1), ZOH-exact, with b from the :class:`~phri_sim.admittance.DampingSchedule`: V_ref;
4. differential IK (DLS, orientation hold, null-space posture, velocity limits) to joint references, which the
   joint servos (with gravity compensation) track, with the reference velocity fed forward;
5. the protective-stop checks; the step's signals go to the recorder;
6. physics integration over the control period with the hand force applied at the grip.

Steps 2-5 are one numba kernel, :func:`_control_tick`, since they run 500 times per simulated second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
import pandas as pd

from phri_sim._checks import require_numbers
from phri_sim.admittance import DampingLevels, DampingSchedule, is_damping
from phri_sim.drilling import Spindle, SpindleConfig
from phri_sim.errors import ConfigError
from phri_sim.ik import IKConfig, dls_joint_velocity, orientation_error
from phri_sim.safety import SafetyLimits, StopReason
from phri_sim.scene import SceneConditions, build_model
from phri_sim.sensing import SensorConfig, compensate_payload, lowpass_alpha
from phri_sim.simulation import Simulation

__all__ = ["CONTROL_PERIOD_S", "SIGNAL_COLUMNS", "Testbed", "TestbedConfig"]

CONTROL_PERIOD_S = 0.002
"""The paper's 500 Hz control loop."""

SIGNAL_COLUMNS: tuple[str, ...] = (
    "t",
    "b",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "vref_x",
    "vref_y",
    "vref_z",
    "fh_x",
    "fh_y",
    "fh_z",
    "fh_applied_x",
    "fh_applied_y",
    "fh_applied_z",
    "fenv_x",
    "fenv_y",
    "fenv_z",
    "fint_x",
    "fint_y",
    "fint_z",
    "depth",
    "contact",
    "q1",
    "q2",
    "q3",
    "q4",
    "q5",
    "q6",
    "q7",
    "q_workpiece",
)
"""Columns the testbed records at every control step.

Units: ``t`` [s]; ``b`` [Ns/m]; tip position ``x y z`` [m] and velocity ``vx..vz`` [m/s] in the world frame; the
admittance output ``vref_*`` [m/s]; forces [N] in the world frame: ``fh_*`` the hand force as the controller measured
it (handle sensor, compensated and low-passed; the admittance's input is this through the sensors' deadband),
``fh_applied_*`` the force the human actually applied, ``fenv_*`` the environment
force on the tool (tool sensor, compensated) and ``fint_*`` = F_h + F_env; ``depth`` [m] into the workpiece (spring
compression, or hole depth on the drilling board); ``contact`` 1 while the bit touches the workpiece; arm joint
angles ``q1..q7`` [rad] and the workpiece's slide displacement ``q_workpiece`` [m] (for replay and visualization).
"""

_C = {name: i for i, name in enumerate(SIGNAL_COLUMNS)}
_COL_T, _COL_B, _COL_X, _COL_V, _COL_VREF = _C["t"], _C["b"], _C["x"], _C["vx"], _C["vref_x"]
_COL_FH, _COL_FHA, _COL_FENV, _COL_FINT = _C["fh_x"], _C["fh_applied_x"], _C["fenv_x"], _C["fint_x"]
_COL_DEPTH, _COL_CONTACT, _COL_Q, _COL_QWP = _C["depth"], _C["contact"], _C["q1"], _C["q_workpiece"]

# Scalar parameters of the kernel (indices into the float vector ``p``).
_P_DT, _P_MASS, _P_IK_DAMP, _P_K_ORI, _P_K_POST, _P_ALPHA_F, _P_ALPHA_A, _P_DEADBAND = range(8)
_P_M_HANDLE, _P_M_TOOL, _P_VMAX, _P_FH_MAX, _P_FENV_MAX, _P_STOP_MARGIN, _P_IK_MARGIN, _P_QD_FACTOR = range(8, 16)
_P_SURFACE_X, _P_DEPTH_FROM_JOINT = 16, 17
_NP = 18
# Per-joint vectors (rows of ``pj``) and the desired tool orientation.
_PJ_QD_MAX, _PJ_Q_LO, _PJ_Q_HI, _PJ_KV_KP, _PJ_POSTURE, _PJ_QD_RATED = range(6)
# State vector ``s``.
_S_VREF, _S_FH, _S_FENV, _S_VPREV, _S_ACC, _S_OFF_H, _S_OFF_T, _S_TRUE_OFF_H, _S_TRUE_OFF_T = (
    0,
    3,
    6,
    9,
    12,
    15,
    18,
    21,
    24,
)
_NS = 27


@dataclass(frozen=True)
class TestbedConfig:
    """Everything that defines a testbed, with the paper's values as defaults.

    Attributes:
        scene: Workpiece and target geometry of the trial.
        control_period_s: Control period in [s] (500 Hz).
        admittance_mass_kg: Admittance mass m of eq. (1) in [kg], equal on all three DOF.
        damping: The damping levels b_low, b_med, b_high in [Ns/m].
        initial_damping_ns_per_m: b at the start of a trial in [Ns/m] (None: b_med, as in the paper).
        transition_s: Duration t_w of each damping change along the cubic, in [s].
        ik: Differential-IK parameters.
        sensors: F/T sensor model and compensation.
        safety: Protective-stop thresholds.
        spindle: The drill's vibration on the drilling board (ignored on the spring).
        max_duration_s: Recorder capacity hint in [s]; the recorder grows if a trial lasts longer.
    """

    scene: SceneConditions = field(default_factory=SceneConditions)
    control_period_s: float = CONTROL_PERIOD_S
    admittance_mass_kg: float = 50.0
    damping: DampingLevels = field(default_factory=DampingLevels)
    initial_damping_ns_per_m: float | None = None
    transition_s: float = 0.2
    ik: IKConfig = field(default_factory=IKConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    spindle: SpindleConfig = field(default_factory=SpindleConfig)
    max_duration_s: float = 30.0

    __test__ = False  # not a pytest test class, despite the name

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        for key, kind in (
            ("scene", SceneConditions),
            ("damping", DampingLevels),
            ("ik", IKConfig),
            ("sensors", SensorConfig),
            ("safety", SafetyLimits),
            ("spindle", SpindleConfig),
        ):
            if not isinstance(getattr(self, key), kind):
                raise ConfigError(f"{key} must be a {kind.__name__}, not {type(getattr(self, key)).__name__}")
        if not (0.0005 <= self.control_period_s <= 0.02):
            raise ConfigError(f"control_period_s={self.control_period_s} must be in [0.0005, 0.02] s")
        if not (math.isfinite(self.admittance_mass_kg) and 1.0 <= self.admittance_mass_kg <= 1000.0):
            raise ConfigError(f"admittance_mass_kg={self.admittance_mass_kg} must be in [1, 1000] kg")
        if self.initial_damping_ns_per_m is not None and not is_damping(self.initial_damping_ns_per_m):
            raise ConfigError("initial_damping_ns_per_m must be in [1, 10000] Ns/m")
        if not (0.0 <= self.transition_s <= 5.0):
            raise ConfigError(f"transition_s={self.transition_s} must be in [0, 5] s")
        if not (0.1 <= self.max_duration_s <= 3600.0):
            raise ConfigError(f"max_duration_s={self.max_duration_s} must be in [0.1, 3600] s")

    @property
    def initial_damping(self) -> float:
        """Damping at the start of a trial [Ns/m]."""
        if self.initial_damping_ns_per_m is None:
            return self.damping.med_ns_per_m
        return self.initial_damping_ns_per_m


@numba.njit(cache=True)
def _sensor_force(
    sd: np.ndarray,
    adr: int,
    noise: np.ndarray,
    col: int,
    s: np.ndarray,
    true_off: int,
    off: int,
    rot: np.ndarray,
    mass: float,
    acc: np.ndarray,
    filt: int,
    alpha: float,
    deadband: float,
    measured: np.ndarray,
    out: np.ndarray,
) -> None:
    """One sensor: reading with offset and noise, payload compensation and low-pass (the measurement, into
    ``measured``), then the deadband (the admittance's input, into ``out``)."""
    reading = np.empty(3)
    for i in range(3):
        reading[i] = sd[adr + i] + s[true_off + i] + noise[col + i]
    compensate_payload(reading, s[off : off + 3], rot, mass, acc, out)
    norm2 = 0.0
    for i in range(3):
        s[filt + i] += alpha * (out[i] - s[filt + i])
        norm2 += s[filt + i] * s[filt + i]
        measured[i] = s[filt + i]
    passes = norm2 >= deadband * deadband
    for i in range(3):
        out[i] = s[filt + i] if passes else 0.0


@numba.njit(cache=True)
def _control_tick(
    t: float,
    b: float,
    hand: np.ndarray,
    sd: np.ndarray,
    site_xpos: np.ndarray,
    site_xmat: np.ndarray,
    xanchor: np.ndarray,
    xaxis: np.ndarray,
    qpos: np.ndarray,
    qvel: np.ndarray,
    ctrl: np.ndarray,
    xfrc: np.ndarray,
    idx: np.ndarray,
    p: np.ndarray,
    pj: np.ndarray,
    rot_des: np.ndarray,
    s: np.ndarray,
    qref: np.ndarray,
    noise: np.ndarray,
    row: np.ndarray,
) -> int:
    """Sensing, admittance, IK and safety for one control step; writes ``ctrl``, the hand force and ``row``."""
    tip, hsite, tsite, hadr, tadr, vadr, hbody, wq = idx[0], idx[1], idx[2], idx[3], idx[4], idx[5], idx[6], idx[7]
    bit_found, robot_found = sd[idx[8]], sd[idx[9]]
    contact = 1 if bit_found > 0 else 0
    dt = p[_P_DT]
    v = np.empty(3)
    for i in range(3):
        v[i] = sd[vadr + i]
    # Acceleration estimate of the payload from the measured velocity (finite difference, low-passed).
    acc = s[_S_ACC : _S_ACC + 3]
    for i in range(3):
        acc[i] += p[_P_ALPHA_A] * ((v[i] - s[_S_VPREV + i]) / dt - acc[i])
        s[_S_VPREV + i] = v[i]
    # Measured forces (what is recorded and what the models see) and the admittance's deadbanded inputs.
    fh = np.empty(3)
    fenv = np.empty(3)
    fh_in = np.empty(3)
    fenv_in = np.empty(3)
    _sensor_force(
        sd,
        hadr,
        noise,
        0,
        s,
        _S_TRUE_OFF_H,
        _S_OFF_H,
        site_xmat[hsite],
        p[_P_M_HANDLE],
        acc,
        _S_FH,
        p[_P_ALPHA_F],
        p[_P_DEADBAND],
        fh,
        fh_in,
    )
    _sensor_force(
        sd,
        tadr,
        noise,
        3,
        s,
        _S_TRUE_OFF_T,
        _S_OFF_T,
        site_xmat[tsite],
        p[_P_M_TOOL],
        acc,
        _S_FENV,
        p[_P_ALPHA_F],
        p[_P_DEADBAND],
        fenv,
        fenv_in,
    )
    fint = np.empty(3)
    fint_in = np.empty(3)
    for i in range(3):
        fint[i] = fh[i] + fenv[i]
        fint_in[i] = fh_in[i] + fenv_in[i]

    # Admittance, eq. (1), zero-order hold.
    a = math.exp(-b * dt / p[_P_MASS])
    g = (1.0 - a) / b
    for i in range(3):
        s[_S_VREF + i] = a * s[_S_VREF + i] + g * fint_in[i]
    # Differential IK at the tip: Jacobian of revolute joints from their anchors and axes.
    jac = np.empty((6, 7))
    ptip = site_xpos[tip]
    for j in range(7):
        ax, ay, az = xaxis[j, 0], xaxis[j, 1], xaxis[j, 2]
        rx, ry, rz = ptip[0] - xanchor[j, 0], ptip[1] - xanchor[j, 1], ptip[2] - xanchor[j, 2]
        jac[0, j] = ay * rz - az * ry
        jac[1, j] = az * rx - ax * rz
        jac[2, j] = ax * ry - ay * rx
        jac[3, j] = ax
        jac[4, j] = ay
        jac[5, j] = az
    twist = np.empty(6)
    err = np.empty(3)
    orientation_error(site_xmat[tip], rot_des, err)
    for i in range(3):
        twist[i] = s[_S_VREF + i]
        twist[3 + i] = p[_P_K_ORI] * err[i]
    posture = np.empty(7)
    for j in range(7):
        posture[j] = p[_P_K_POST] * (pj[_PJ_POSTURE, j] - qpos[j])
    qdot = np.empty(7)
    dls_joint_velocity(jac, twist, posture, p[_P_IK_DAMP], pj[_PJ_QD_MAX], qdot)
    margin = p[_P_IK_MARGIN]
    for j in range(7):
        qref[j] = min(max(qref[j] + qdot[j] * dt, pj[_PJ_Q_LO, j] + margin), pj[_PJ_Q_HI, j] - margin)
        ctrl[j] = qref[j] + pj[_PJ_KV_KP, j] * qdot[j]

    # Depth into the workpiece along the drilling direction (+x): the spring's compression (the tip beyond the
    # plate's rest surface), or the drilled hole's depth (the cutting layer's displacement).
    depth = qpos[wq] if p[_P_DEPTH_FROM_JOINT] > 0.0 else max(0.0, ptip[0] - p[_P_SURFACE_X])

    # Protective stops.
    code = 0
    speed2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    fh2 = fh[0] * fh[0] + fh[1] * fh[1] + fh[2] * fh[2]
    fe2 = fenv[0] * fenv[0] + fenv[1] * fenv[1] + fenv[2] * fenv[2]
    finite = math.isfinite(speed2) and math.isfinite(fh2) and math.isfinite(fe2)
    finite = finite and math.isfinite(hand[0]) and math.isfinite(hand[1]) and math.isfinite(hand[2])
    for j in range(7):
        finite = finite and math.isfinite(qpos[j]) and math.isfinite(qvel[j])
    if not finite:
        code = 5
    else:
        for j in range(7):
            if abs(qvel[j]) > p[_P_QD_FACTOR] * pj[_PJ_QD_RATED, j]:
                code = 6
        if code == 0:
            if fh2 > p[_P_FH_MAX] * p[_P_FH_MAX]:
                code = 1
            elif fe2 > p[_P_FENV_MAX] * p[_P_FENV_MAX]:
                code = 2
            elif speed2 > p[_P_VMAX] * p[_P_VMAX]:
                code = 3
            else:
                stop_margin = p[_P_STOP_MARGIN]
                for j in range(7):
                    if qpos[j] < pj[_PJ_Q_LO, j] + stop_margin or qpos[j] > pj[_PJ_Q_HI, j] - stop_margin:
                        code = 4
                if code == 0 and robot_found > bit_found:
                    code = 8
    if code != 0:
        # Protective stop: brake to the measured position, no velocity reference.
        for i in range(3):
            s[_S_VREF + i] = 0.0
        for j in range(7):
            qref[j] = qpos[j]
            ctrl[j] = qpos[j]
        for i in range(3):
            xfrc[hbody, i] = 0.0
    else:
        for i in range(3):
            xfrc[hbody, i] = hand[i]

    row[_COL_T] = t
    row[_COL_B] = b
    for i in range(3):
        row[_COL_X + i] = ptip[i]
        row[_COL_V + i] = v[i]
        row[_COL_VREF + i] = s[_S_VREF + i]
        row[_COL_FH + i] = fh[i]
        row[_COL_FHA + i] = hand[i]
        row[_COL_FENV + i] = fenv[i]
        row[_COL_FINT + i] = fint[i]
    row[_COL_DEPTH] = depth
    row[_COL_CONTACT] = contact
    for j in range(7):
        row[_COL_Q + j] = qpos[j]
    row[_COL_QWP] = qpos[idx[10]]
    return code


class Testbed:
    """An iiwa7 testbed for one trial, stepped at the control rate with a supplied hand force.

    Args:
        config: The testbed's configuration.
        rng: Random generator for the sensors' noise and offsets (pass a seeded one for reproducible runs).
    """

    __test__ = False  # not a pytest test class, despite the name
    _NOISE_BLOCK = 4096

    def __init__(self, config: TestbedConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.sim = Simulation(build_model(config.scene), config.control_period_s)
        self._build_parameters()
        self._spindle: Spindle | None = None
        if self.sim.cut_joint is not None:
            self._spindle = Spindle(config.spindle, rng)
            lip_hz = config.spindle.lip_frequency_hz
            if lip_hz >= 0.5 / config.control_period_s:  # sampled once per control step
                raise ConfigError(
                    f"the spindle's two-lip ripple ({lip_hz:g} Hz) is above the Nyquist frequency of the "
                    f"{config.control_period_s * 1e3:g} ms control step"
                )
        self.reset()

    # -- construction -------------------------------------------------------------------------------------------
    def _build_parameters(self) -> None:
        cfg, sim = self.config, self.sim
        dt = cfg.control_period_s
        p = np.zeros(_NP)
        p[_P_DT] = dt
        p[_P_MASS] = cfg.admittance_mass_kg
        p[_P_IK_DAMP] = cfg.ik.damping
        p[_P_K_ORI] = cfg.ik.orientation_gain_per_s
        p[_P_K_POST] = cfg.ik.posture_gain_per_s
        p[_P_ALPHA_F] = lowpass_alpha(cfg.sensors.lowpass_hz, dt)
        p[_P_ALPHA_A] = lowpass_alpha(cfg.sensors.accel_lowpass_hz, dt)
        p[_P_DEADBAND] = cfg.sensors.deadband_n
        p[_P_M_HANDLE] = sim.handle_payload_kg
        p[_P_M_TOOL] = sim.tool_payload_kg
        p[_P_VMAX] = cfg.safety.max_speed_m_per_s
        p[_P_FH_MAX] = cfg.safety.max_hand_force_n
        p[_P_FENV_MAX] = cfg.safety.max_env_force_n
        p[_P_STOP_MARGIN] = cfg.safety.joint_limit_margin_rad
        # The IK's clamp sits at or inside the stop's margin, so the stop acts first: a joint that nears its limit ends
        # the trial with a reported protective stop instead of being clamped silently (the clamp is a backstop).
        p[_P_IK_MARGIN] = min(cfg.ik.joint_limit_margin_rad, cfg.safety.joint_limit_margin_rad)
        p[_P_QD_FACTOR] = cfg.safety.max_joint_speed_factor
        p[_P_SURFACE_X] = sim.workpiece_surface_x
        p[_P_DEPTH_FROM_JOINT] = 1.0 if sim.cut_joint is not None else 0.0
        self._p = p
        pj = np.zeros((6, 7))
        pj[_PJ_QD_MAX] = cfg.ik.velocity_limit_fraction * sim.joint_velocity_limit
        pj[_PJ_Q_LO] = sim.joint_range[:, 0]
        pj[_PJ_Q_HI] = sim.joint_range[:, 1]
        pj[_PJ_KV_KP] = sim.servo_kv_over_kp
        pj[_PJ_POSTURE] = sim.home_qpos
        pj[_PJ_QD_RATED] = sim.joint_velocity_limit
        self._pj = pj
        self._idx = np.array(
            [
                sim.tip_site,
                sim.handle_site,
                sim.tool_site,
                sim.handle_force_adr,
                sim.tool_force_adr,
                sim.tip_velocity_adr,
                sim.handle_body,
                sim.cut_qpos if sim.cut_joint is not None else sim.workpiece_qpos,
                sim.bit_contact_adr,
                sim.robot_contact_adr,
                sim.workpiece_qpos,
            ],
            dtype=np.int64,
        )

    def reset(self) -> None:
        """Home the arm, draw new sensor offsets, tare both sensors at rest, and restart the trial clock at 0."""
        cfg, sim = self.config, self.sim
        sim.reset()
        self._s = np.zeros(_NS)
        self._s[_S_TRUE_OFF_H : _S_TRUE_OFF_H + 3] = self._rng.normal(0.0, cfg.sensors.offset_std_n, 3)
        self._s[_S_TRUE_OFF_T : _S_TRUE_OFF_T + 3] = self._rng.normal(0.0, cfg.sensors.offset_std_n, 3)
        self._qref = sim.qpos[:7].copy()
        self._rot_des = sim.site_xmat[sim.tip_site].copy()
        self._refill_noise()
        self._tare()
        self._schedule = DampingSchedule(cfg.initial_damping, cfg.transition_s)
        self._spindle_running = self._spindle is not None and cfg.spindle.switch_on == "start"
        sim.set_cutting(self._spindle_running)  # the bit cuts only while it turns
        capacity = math.ceil(cfg.max_duration_s / cfg.control_period_s) + 1
        self._rec = np.zeros((capacity, len(SIGNAL_COLUMNS)))
        self._k = 0
        self.stop_reason = StopReason.NONE

    def _refill_noise(self) -> None:
        self._noise = self._rng.normal(0.0, self.config.sensors.noise_std_n, (self._NOISE_BLOCK, 6))
        self._noise_i = 0

    def _tare(self) -> None:
        """Average both sensors at rest with the hand off, and store the offsets that make them read zero."""
        sim = self.sim
        n = max(1, round(self.config.sensors.tare_s / self.config.control_period_s))
        sums = np.zeros(6)
        for _ in range(n):
            sim.sense()
            if self._noise_i >= self._NOISE_BLOCK:
                self._refill_noise()
            noise = self._noise[self._noise_i]
            self._noise_i += 1
            sums[:3] += sim.sensordata[sim.handle_force_adr : sim.handle_force_adr + 3] + noise[:3]
            sums[3:] += sim.sensordata[sim.tool_force_adr : sim.tool_force_adr + 3] + noise[3:]
            sim.ctrl[:7] = self._qref
            sim.actuate()
        sim.sense()
        mean = sums / n
        up = np.array([0.0, 0.0, 9.81])
        for off, true_off, site, mass, part in (
            (_S_OFF_H, _S_TRUE_OFF_H, sim.handle_site, sim.handle_payload_kg, mean[:3]),
            (_S_OFF_T, _S_TRUE_OFF_T, sim.tool_site, sim.tool_payload_kg, mean[3:]),
        ):
            rot = sim.site_xmat[site].reshape(3, 3)
            # At rest the compensated force must be zero: R (reading - offset) = m (0, 0, 9.81).
            self._s[off : off + 3] = part + self._s[true_off : true_off + 3] - rot.T @ (mass * up)

    # -- stepping -----------------------------------------------------------------------------------------------
    def step(self, hand_force_n: np.ndarray) -> bool:
        """Advance one control step with the hand force ``hand_force_n`` [N] (world frame) at the grip.

        Returns:
            True while the robot runs; False once a protective stop happened (see :attr:`stop_reason`). After a
            stop, further calls do nothing.
        """
        if self.stop_reason:
            return False
        sim = self.sim
        sim.sense()
        if sim.new_warnings():
            # MuJoCo reset the data to qpos0 after a bad qpos/qvel/qacc: stop before the reset state is recorded or
            # controlled from (checked every step; a check every 50 steps reported the blow-up as a speed stop).
            self.stop_reason = StopReason.SIMULATOR_WARNING
            return False
        k = self._k
        if k >= self._rec.shape[0]:
            self._rec = np.concatenate([self._rec, np.zeros_like(self._rec)])
        if self._noise_i >= self._NOISE_BLOCK:
            self._refill_noise()
        t = k * self.config.control_period_s
        code = _control_tick(
            t,
            self._schedule.value(t),
            hand_force_n,
            sim.sensordata,
            sim.site_xpos,
            sim.site_xmat,
            sim.xanchor,
            sim.xaxis,
            sim.qpos,
            sim.qvel,
            sim.ctrl,
            sim.xfrc_applied,
            self._idx,
            self._p,
            self._pj,
            self._rot_des,
            self._s,
            self._qref,
            self._noise[self._noise_i],
            self._rec[k],
        )
        self._noise_i += 1
        self._k = k + 1
        if code:
            self.stop_reason = StopReason(code)
            sim.ctrl[:7] = sim.qpos[:7]
            sim.actuate()
            return False
        if self._spindle is not None:
            axis = sim.site_xmat[sim.tip_site].reshape(3, 3)[:, 2]
            row = self._rec[k]
            # The workpiece pushes back on the bit: the thrust is the tool sensor's force against the bit's axis.
            thrust = -float(row[_COL_FENV : _COL_FENV + 3] @ axis) if row[_COL_CONTACT] > 0 else 0.0
            sim.xfrc_applied[sim.motor_body, :3] = self._spindle.update(t, axis, thrust, self._spindle_running)
        sim.actuate()
        return True

    def start_spindle(self) -> None:
        """Switch the drill's motor on (on the drilling board; nothing happens on the spring): from now on the bit
        cuts and vibrates."""
        self._spindle_running = self._spindle is not None
        self.sim.set_cutting(self._spindle_running)

    @property
    def has_spindle(self) -> bool:
        """Whether the scene has a drill whose motor can run (the drilling board)."""
        return self._spindle is not None

    @property
    def spindle_running(self) -> bool:
        """Whether the drill's motor runs (always False on the spring)."""
        return self._spindle_running

    def set_damping_target(self, damping_ns_per_m: float) -> None:
        """Move b to ``damping_ns_per_m`` along the cubic, starting now."""
        self._schedule.set_target(damping_ns_per_m, self.time_s)

    # -- observations ---------------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Trial time of the next step in [s] (0 at the first step after taring)."""
        return self._k * self.config.control_period_s

    @property
    def steps(self) -> int:
        """Number of control steps taken in this trial."""
        return self._k

    @property
    def damping_target_ns_per_m(self) -> float:
        """The damping the schedule holds or is moving to [Ns/m]."""
        return self._schedule.target_ns_per_m

    @property
    def last(self) -> np.ndarray:
        """The signals of the latest step, in :data:`SIGNAL_COLUMNS` order (zeros before the first step)."""
        return self._rec[max(self._k - 1, 0)]

    def signal(self, name: str) -> np.ndarray:
        """One recorded signal over the steps taken so far (a view)."""
        return self._rec[: self._k, _C[name]]

    def recording(self) -> pd.DataFrame:
        """All recorded signals of this trial, one row per control step."""
        return pd.DataFrame(self._rec[: self._k].copy(), columns=list(SIGNAL_COLUMNS))

    def recording_array(self) -> np.ndarray:
        """The recorded signals as an array (steps x :data:`SIGNAL_COLUMNS`), a view."""
        return self._rec[: self._k]
