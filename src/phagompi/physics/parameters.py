"""The model's coefficients and their defaults, written once (the scene's ``model`` section
and :class:`Parameters` both read :data:`TABLE_1`).

Table 1 of Winkler et al. (2023) gives tau, D_rho, D_p, D_Phi (= D_Psi), kappa, lambda and
r_c, and alpha in [0.5, 10] with beta = 3 alpha; alpha = 4 is our choice in that range.  mu
(the volume constraint's stiffness) and projector_eps (the regularisation of the normals) are
not in the table: ours, documented in docs/model.md.
"""

from __future__ import annotations

from dataclasses import dataclass

#: the defaults of the model's coefficients, by scene key (units: microns and seconds)
TABLE_1 = {
    "alpha": 4.0,            # actin ratcheting velocity (in table 1's range)
    "beta_per_alpha": 3.0,   # beta = 3 alpha
    "kappa": 12.0,
    "lambda": 10.0,
    "tau": 10.0,
    "D_rho": 0.5,
    "D_p": 0.2,
    "D_phi": 0.5,
    "r_c": 14.0,
    "mu": 0.02,              # not in table 1
    "projector_eps": 1e-3,   # not in table 1
}


@dataclass(frozen=True)
class Parameters:
    """The coefficients of eqs. (1)-(2) that are not a body's (:data:`TABLE_1` as defaults)."""

    alpha: float = TABLE_1["alpha"]
    mu: float = TABLE_1["mu"]
    D_rho: float = TABLE_1["D_rho"]
    D_p: float = TABLE_1["D_p"]
    tau: float = TABLE_1["tau"]
    surface_tension_correction: bool = False
    projector_eps: float = TABLE_1["projector_eps"]

    @classmethod
    def from_scene(cls, m):
        """From a resolved scene's ``model`` section."""
        return cls(alpha=m["alpha"], mu=m["mu"], D_rho=m["D_rho"], D_p=m["D_p"], tau=m["tau"],
                   surface_tension_correction=m["surface_tension_correction"],
                   projector_eps=m["projector_eps"])
