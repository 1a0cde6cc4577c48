"""The inputs of a run as the engine simulated them, recorded in ``results.json`` (``inputs``).

A run's numbers follow from three inputs besides the chain's geometry: the static D-H errors
(the rig file's × ``static_scale``), the random motion errors (the σ of each drive source and
the joint motion errors they give, Eq. 17) and the scatter of the fixed part's pose (Eq. 16).
``results.json`` records them as used, in the model's units (mm and rad), so that the report,
``tolerance diff`` and any reader of the file see the values behind the numbers without
re-reading and re-scaling the rig file (docs/results-schema.md, methods §2.5 and §4.1).
"""

from __future__ import annotations

import numpy as np

from ..model.kinematics import PARAMETERS

__all__ = ["simulated_inputs", "PARAMETER_UNITS"]

#: The unit of each D-H parameter error, in the order of :data:`~tolerance.model.kinematics.PARAMETERS`.
PARAMETER_UNITS = ("rad", "mm", "mm", "rad", "rad")


def simulated_inputs(study) -> dict:
    """``{"static_errors", "motion_errors", "fixed_part"}`` of ``study`` (its rig already scaled),
    JSON-safe: plain floats, lists and strings."""
    rig, sc = study.rig, study.scenario
    chain, drives = rig.chain, rig.drives
    e = np.asarray(rig.static_errors, dtype=float).reshape(chain.n_links, len(PARAMETERS))
    links = [{"joint": rig.joint_names[i], "motion": PARAMETERS[int(chain.joint_slots[i])],
              "values": [float(v) for v in e[i]]} for i in range(chain.n_links)]
    G = np.asarray(drives.G, dtype=float)
    sources = []
    for k, name in enumerate(drives.sources):
        sources.append({
            "source": name,
            "drive": drives.drive_of[k] if drives.drive_of else name,
            "kind": drives.kinds[k] if drives.kinds else None,
            "precision": float(drives.precision[k]),
            "sigma": float(drives.sigma[k]),
            "gains": {rig.joint_names[j]: float(G[j, k]) for j in range(G.shape[0]) if G[j, k] != 0.0},
        })
    joints = [{"joint": n, "unit": u, "sigma": float(s)}
              for n, u, s in zip(rig.joint_names, rig.joint_units, drives.joint_sigma(), strict=True)]
    return {
        "static_errors": {"parameters": list(PARAMETERS), "units": list(PARAMETER_UNITS), "links": links},
        "motion_errors": {"precision_sigmas": float(drives.precision_sigmas), "sources": sources, "joints": joints},
        "fixed_part": {"sigma_position_mm": float(sc.sigma_position), "sigma_tilt_rad": float(sc.sigma_tilt),
                       "sigma_roll_rad": float(sc.sigma_roll), "standoff_mm": float(sc.standoff)},
    }
