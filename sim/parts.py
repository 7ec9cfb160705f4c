"""Part catalogue from the paper's tables, in centimetres, and the unit conversion.

Body shapes 1-6 and link shapes 1-7 are boxes (x, y, z) in cm. For a link, z is
its length along the leg; the link length scale multiplies z only.
"""

BODY_SHAPES_CM: dict[int, tuple[float, float, float]] = {
    1: (10.0, 10.0, 4.0),
    2: (15.0, 10.0, 4.0),
    3: (20.0, 10.0, 4.0),
    4: (10.0, 5.0, 4.0),
    5: (15.0, 5.0, 4.0),
    6: (7.0, 5.0, 4.0),
}

LINK_SHAPES_CM: dict[int, tuple[float, float, float]] = {
    1: (1.0, 1.0, 4.0),
    2: (4.0, 1.0, 4.0),
    3: (1.0, 4.0, 4.0),
    4: (1.0, 4.0, 2.0),
    5: (1.0, 4.0, 7.0),
    6: (1.0, 1.0, 7.0),
    7: (1.0, 1.0, 10.0),
}

DENSITY_G_PER_CM3 = 2.5

# Ranges of the alleles (paper, allele table).
SCALE_RANGE = (0.5, 1.5)
LEG_COUNTS = (2, 3, 4, 5, 6)
LINK_COUNTS = (2, 3)


def cm_to_m(value_cm: float) -> float:
    """The one place where design-level centimetres become simulator metres."""
    return value_cm * 0.01


def box_mass_kg(size_cm: tuple[float, float, float]) -> float:
    """Mass of a uniform box of the catalogue density (2.5 g/cm3)."""
    x, y, z = size_cm
    return x * y * z * DENSITY_G_PER_CM3 / 1000.0
