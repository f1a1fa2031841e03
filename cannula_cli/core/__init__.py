"""The numerical core of cannula: numpy and scipy only, no I/O, no printing.

Internal unit system (one for the whole core, converted once by ``specs``):
lengths in mm, angles in rad, forces in N, moduli in MPa (N/mm^2). So a
bending stiffness E I is in N mm^2, a transmission stiffness c = G J / L in
N mm/rad, a curvature in 1/mm and an energy in N mm = mJ.

Array shapes are written with these letters: W waypoints of a path (in
visiting order), N paths or configurations solved side by side, n tubes
(outermost first), M measured points, m links. ``K`` is always a bending
stiffness E I.

Where each equation of the paper lives:

==============  ===============================================  ============================
eq. (1)         link lengths from sorted transition points       ``core.links``
eq. (2)         link curvature components and arc parameters     ``core.kinematics``
eq. (3)         elastic energy, its gradient and Hessian         ``core.energy``
eq. (4)         product of exponentials, shape and tip pose      ``core.kinematics``
eqs. (5)-(11)   the two-tube closed forms (corrected eq. 11)     ``core.two_tube``
eq. (12)        b1, b2 from material and geometry; I, J, G, c    ``core.two_tube``, ``core.tubes``
eq. (13)        tolerance propagation                            ``analysis.tolerance``
Sec. IV-B       local minimum by continuation, snaps             ``core.continuation`` (engine),
                                                                 ``core.equilibrium`` (eq. 3)
compiled loop   eqs. (1)-(4), Newton and falls per configuration ``core.compiled_transmission``
rod model       distributed torsion, loads (Cosserat rods)       ``core.cosserat``
Jacobians       d tip / d joints, snap margins                   ``core.differential``
robot object    tubes, mechanics, calibration, loads, offsets    ``core.model``
parameters      the registry of fitted parameters and effects    ``core.parameters``
==============  ===============================================  ============================
"""
