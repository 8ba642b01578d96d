#!/usr/bin/env python3
"""Reference dynamics of the limb robot from Pinocchio, an independent rigid-body library.

Builds the seed's planar 3R chain (DH table 1: revolute joints about z, a_i = l_i along x)
with uniform-rod links from Table 2, then evaluates CRBA (M), the nonlinear effects without
gravity (C q'), generalised gravity (G) and RNEA (tau) at seeded random states. The output,
tests/data/limb3_pinocchio.json, is committed; tests/limb3_dynamics.rs compares every term to
1e-9. Re-run after changing the default parameters:

    pip install pin==4.1.0 && python3 tools/pinocchio_reference.py
"""
import json
import pathlib

import numpy as np
import pinocchio as pin

MASSES = [0.650, 0.650, 0.152]
LENGTHS = [0.310, 0.305, 0.190]


def build(gravity):
    model = pin.Model()
    parent = 0
    placement = pin.SE3.Identity()
    for i, (m, l) in enumerate(zip(MASSES, LENGTHS)):
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        izz = m * l * l / 12.0
        # Only I_zz acts in the plane; the others just need to be a valid inertia.
        inertia = pin.Inertia(m, np.array([l / 2.0, 0.0, 0.0]), np.diag([1e-6, izz, izz]))
        model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
        parent = joint
        placement = pin.SE3(np.eye(3), np.array([l, 0.0, 0.0]))
    model.gravity.linear = np.array([gravity[0], gravity[1], 0.0])
    return model


def cases(gravity, seed, count):
    model = build(gravity)
    data = model.createData()
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        q = rng.uniform(-np.pi, np.pi, 3)
        qd = rng.uniform(-3.0, 3.0, 3)
        qdd = rng.uniform(-10.0, 10.0, 3)
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        g = pin.computeGeneralizedGravity(model, data, q)
        coriolis = pin.nonLinearEffects(model, data, q, qd) - g
        tau = pin.rnea(model, data, q, qd, qdd)
        out.append({
            "q": q.tolist(), "qd": qd.tolist(), "qdd": qdd.tolist(),
            "M": m.tolist(), "coriolis": coriolis.tolist(), "gravity": g.tolist(), "tau": tau.tolist(),
        })
    return out


def main():
    sets = [
        {"gravity": [0.0, -9.81], "cases": cases([0.0, -9.81], 2024, 25)},
        {"gravity": [3.0, -9.0], "cases": cases([3.0, -9.0], 7, 10)},
    ]
    doc = {
        "generator": f"tools/pinocchio_reference.py, pinocchio {pin.__version__}",
        "masses_kg": MASSES, "lengths_m": LENGTHS,
        "sets": sets,
    }
    path = pathlib.Path(__file__).resolve().parent.parent / "tests" / "data" / "limb3_pinocchio.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
