"""A plant that is not the excavator: each joint a geared DC motor turning a load with inertia
and friction, in plain Python.

Per joint, with the armature's inductance neglected (its time constant is far below T):
``J w' = Kt (V - Ke w) / R - b w - Tc tanh(w / w_c)``, ``theta' = w``, ``V = duty * supply``.
It integrates ``substeps`` steps a sample, each implicit in the linear damping (motor back-EMF
and viscous friction), so that a stiff damping stays stable. It is simulated (its time waits
for each command: lockstep and ``lab sim`` run it) and reports no truth.

    lab plants examples/plants/dc_motor.py:DcMotor
    lab sim --plant examples/plants/dc_motor.py:DcMotor -c pid -t steps
    lab up --plant examples/plants/dc_motor.py:DcMotor -c fpid
"""

import numpy as np

import lab


class DcMotor(lab.Plant):
    """Two geared DC motors, each turning a load with inertia, viscous and Coulomb friction."""

    name = "dc_motor"  # [plants.dc_motor] in a config
    simulated = True  # its time passes in write(): lockstep and lab sim may run it
    parameters = (  # at the gearbox's output shaft
        lab.Parameter("inertia_kg_m2", "kg m^2", 0.5, (1e-6, 1e3)),
        lab.Parameter("viscous_n_m_s", "N m s", 1.0, (0.0, 1e3)),
        lab.Parameter("coulomb_n_m", "N m", 2.0, (0.0, 1e3)),
        lab.Parameter("torque_constant_n_m_a", "N m/A", 20.0, (1e-3, 1e3)),
        lab.Parameter("resistance_ohm", "ohm", 4.0, (1e-3, 1e3)),
        lab.Parameter("supply_v", "V", 12.0, (0.1, 1e3)),
        lab.Parameter("stick_speed_rad_s", "rad/s", 1e-3, (1e-6, 1.0), doc="friction's tanh"),
        lab.Parameter("substeps", "", 4, (1, 1000), doc="integration steps a sample"),
    )

    def configure(self, q0, dt):
        self.angle = np.array(q0, dtype=float)  # rad
        self.speed = np.zeros(2)  # rad/s
        self.volts = np.zeros(2)
        self.rad_per_count = self.rig.encoder.rad_per_count  # [rig.encoder]

    def read(self):
        counts = np.round(self.angle / self.rad_per_count).astype(np.int64)
        return counts, counts * self.rad_per_count

    def write(self, duty, dt):
        p = self.params
        self.volts = np.clip(duty, -1.0, 1.0) * p["supply_v"]
        kt, r, j = p["torque_constant_n_m_a"], p["resistance_ohm"], p["inertia_kg_m2"]
        damping = kt * kt / r + p["viscous_n_m_s"]  # back-EMF (Ke = Kt in SI) and viscous
        h = dt / p["substeps"]
        for _ in range(p["substeps"]):
            drive = kt * self.volts / r - p["coulomb_n_m"] * np.tanh(
                self.speed / p["stick_speed_rad_s"]
            )
            self.speed = (self.speed + h * drive / j) / (1.0 + h * damping / j)
            self.angle = self.angle + h * self.speed

    def off(self):
        self.volts = np.zeros(2)
