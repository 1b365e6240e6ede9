"""Built-in material database: proppants and the platen steel, with sources.

Elastic constants of the three proppants are the seed lecture's table (Young's modulus and Poisson's
ratio, "Application: Proppant Deformation"); densities are typical apparent (grain) densities; restitution
0.3 and friction 0.5 are the values the seed deck uses for every pair.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    name: str
    youngs_modulus_pa: float
    poissons_ratio: float
    density_kg_m3: float
    restitution: float
    friction: float
    source: str

    @property
    def shear_modulus_pa(self) -> float:
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poissons_ratio))


_SEED = "seed lecture table (E, nu); restitution 0.3 and friction 0.5 as in the seed deck"

PROPPANTS: dict[str, Material] = {
    "silica_sand": Material(
        "silica_sand", 70e9, 0.17, 2650.0, 0.3, 0.5,
        _SEED + "; density: quartz grain density 2650 kg/m3 (Ottawa/Northern White sand)",
    ),
    "resin_coated": Material(
        "resin_coated", 220e9, 0.19, 2550.0, 0.3, 0.5,
        _SEED + "; density: resin-coated sand apparent density ~2550 kg/m3 (ISO 13503-2 data sheets)",
    ),
    "ceramic": Material(
        "ceramic", 375e9, 0.22, 3270.0, 0.3, 0.5,
        _SEED + "; density: intermediate-density ceramic apparent density ~3270 kg/m3",
    ),
}

#: The platens (and primitive side walls) get their own atom type so the contact law sees a stiff wall.
PLATEN_STEEL = Material(
    "platen_steel", 200e9, 0.30, 7850.0, 0.3, 0.5,
    "structural steel, E 200 GPa, nu 0.30, 7850 kg/m3 (handbook values); e and mu as the proppant pairs",
)


def proppant(name: str) -> Material:
    return PROPPANTS[name]
