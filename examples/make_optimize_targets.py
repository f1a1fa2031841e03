"""Make examples/snapping_prototype_targets.csv: 20 tip positions of a gentler prototype.

The prototype with precurvatures 0.0065 (tube) and 0.0085 /mm (wire) is moved
to 20 seeded random joint values inside the prototype's limits (its tube
fixed at rho 30 mm, the wire's rotation relative to the tube within +-120 deg,
which that gentle set reaches without snapping), and each tip position is a
target. Run from the repository root: python examples/make_optimize_targets.py
"""

import dataclasses

import numpy as np

from cannula_cli.core.forward import forward_kinematics
from cannula_cli.specs.loading import load_design

design = load_design("examples/snapping_prototype.toml")
t1, t2 = design.robot.tubes.tubes
gentle = dataclasses.replace(design.robot.tubes, tubes=(dataclasses.replace(t1, section_curvatures=(0.0065,)),
                                                        dataclasses.replace(t2, section_curvatures=(0.0085,))))
rng = np.random.default_rng(3)
rows = ["target,x_mm,y_mm,z_mm"]
for k in range(20):
    rho = np.array([30.0, rng.uniform(45.0, 95.0)])
    a1 = rng.uniform(-180.0, 180.0)
    alpha = np.radians([a1, a1 + rng.uniform(-120.0, 120.0)])
    fk = forward_kinematics(gentle, np.array([[30.0, 40.0], rho]), np.array([[0.0, 0.0], alpha]), "transmission")
    p = fk.configurations[-1].T_tip[:3, 3]
    rows.append(f"t{k + 1:02d},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}")
open("examples/snapping_prototype_targets.csv", "w").write("\n".join(rows) + "\n")
