#!/usr/bin/env python3
"""Writes the Rerun blueprints (viewer layouts) the server appends to session recordings:
assets/rerun/limb3.rbl and assets/rerun/bws.rbl. The Rust SDK (0.24) has no blueprint
builder, so they are made here with rerun-sdk of the same version and committed.

    pip install rerun-sdk==0.24.1 && python3 tools/make_blueprints.py
"""
import pathlib

import rerun.blueprint as rrb

APP = "rehab-console"
OUT = pathlib.Path(__file__).resolve().parent.parent / "assets" / "rerun"


def joint_views(joint):
    origin = f"/limb3/{joint}"
    return rrb.Vertical(
        rrb.TimeSeriesView(name=f"{joint}: angle set vs actual (rad)", origin=origin,
                           contents=["$origin/q_set", "$origin/q"]),
        rrb.TimeSeriesView(name=f"{joint}: torques (N m)", origin=origin,
                           contents=["$origin/tau", "$origin/tau_position", "$origin/tau_force",
                                     "$origin/tau_h", "$origin/tau_ref"]),
        rrb.TimeSeriesView(name=f"{joint}: error (rad)", origin=origin, contents=["$origin/e"]),
    )


limb3 = rrb.Blueprint(
    rrb.Horizontal(
        joint_views("hip"),
        joint_views("knee"),
        joint_views("ankle"),
        rrb.Vertical(
            rrb.Spatial2DView(name="limb pose", origin="/limb3/pose"),
            rrb.TimeSeriesView(name="cuff forces (N)", origin="/limb3",
                               contents=["$origin/*/cuff_force"]),
        ),
    ),
    collapse_panels=True,
)

bws = rrb.Blueprint(
    rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(name="chair position set vs actual (m)", origin="/bws",
                               contents=["$origin/x_d", "$origin/x"]),
            rrb.TimeSeriesView(name="spring angle set vs actual (rad)", origin="/bws",
                               contents=["$origin/phi_d", "$origin/phi"]),
            rrb.TimeSeriesView(name="tracking errors", origin="/bws",
                               contents=["$origin/e_p", "$origin/e_a"]),
        ),
        rrb.Vertical(
            rrb.TimeSeriesView(name="support force (N)", origin="/bws",
                               contents=["$origin/support_force"]),
            rrb.TimeSeriesView(name="motor torque and its parts (N m)", origin="/bws",
                               contents=["$origin/m_z", "$origin/m_z_pd", "$origin/m_z_comp"]),
            rrb.TimeSeriesView(name="Lyapunov function", origin="/bws",
                               contents=["$origin/lyapunov"]),
        ),
        rrb.Spatial2DView(name="unit (chair travel x20)", origin="/bws/pose"),
    ),
    collapse_panels=True,
)

OUT.mkdir(parents=True, exist_ok=True)
limb3.save(APP, str(OUT / "limb3.rbl"))
bws.save(APP, str(OUT / "bws.rbl"))
print(f"wrote {OUT / 'limb3.rbl'} and {OUT / 'bws.rbl'}")
