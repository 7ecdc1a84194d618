"""Surface materials: how a surface returns a laser pulse, and its semantic label.

A material sets the physics (`Response`: diffuse, vegetation that the beam penetrates, glass that
mostly swallows it, retro-reflectors that shine whatever the angle) and a typical albedo range;
labels follow SemanticKITTI's ids so label files read in its tools. Every face carries its final
material in the mesh, except that facades get glass per hit where a window is
(`returns.window_texture`).
"""

from __future__ import annotations

import enum

import numpy as np


class Response(enum.IntEnum):
    DIFFUSE = 0
    VEGETATION = 1
    GLASS = 2
    RETROREFLECTIVE = 3


class Label(enum.IntEnum):
    """SemanticKITTI label ids."""

    UNLABELED = 0
    CAR = 10
    BICYCLE = 11
    TRUCK = 18
    PERSON = 30
    BICYCLIST = 31
    ROAD = 40
    PARKING = 44
    SIDEWALK = 48
    OTHER_GROUND = 49
    BUILDING = 50
    FENCE = 51
    LANE_MARKING = 60
    VEGETATION = 70
    TRUNK = 71
    TERRAIN = 72
    POLE = 80
    TRAFFIC_SIGN = 81
    MOVING_CAR = 252
    MOVING_BICYCLIST = 253
    MOVING_PERSON = 254
    MOVING_TRUCK = 258


MOVING_LABELS = (Label.MOVING_CAR, Label.MOVING_BICYCLIST, Label.MOVING_PERSON, Label.MOVING_TRUCK)


class Material(enum.IntEnum):
    ASPHALT = 0
    MARKING = 1
    GRASS = 2
    PAVING = 3
    CURB = 4
    FACADE = 5  # walls with windows, decided per hit
    ROOF = 6
    WALL = 7
    FENCE = 8
    FOLIAGE = 9
    TRUNK = 10
    POLE = 11
    SIGN = 12
    CAR_PAINT = 13
    GLASS = 14
    GUARD_RAIL = 15
    CONCRETE = 16
    CLOTHING = 17
    TIRE = 18


# material -> (response, albedo low, albedo high, label)
_TABLE: dict[Material, tuple[Response, float, float, Label]] = {
    Material.CURB: (Response.DIFFUSE, 0.32, 0.5, Label.SIDEWALK),
    Material.FACADE: (Response.DIFFUSE, 0.25, 0.6, Label.BUILDING),
    Material.ROOF: (Response.DIFFUSE, 0.15, 0.35, Label.BUILDING),
    Material.WALL: (Response.DIFFUSE, 0.25, 0.5, Label.FENCE),
    Material.FENCE: (Response.DIFFUSE, 0.2, 0.45, Label.FENCE),
    Material.FOLIAGE: (Response.VEGETATION, 0.3, 0.55, Label.VEGETATION),
    Material.TRUNK: (Response.DIFFUSE, 0.2, 0.35, Label.TRUNK),
    Material.POLE: (Response.DIFFUSE, 0.3, 0.5, Label.POLE),
    Material.SIGN: (Response.RETROREFLECTIVE, 0.8, 0.99, Label.TRAFFIC_SIGN),
    Material.CAR_PAINT: (Response.DIFFUSE, 0.1, 0.6, Label.CAR),
    Material.GLASS: (Response.GLASS, 0.05, 0.15, Label.CAR),
    Material.GUARD_RAIL: (Response.DIFFUSE, 0.35, 0.6, Label.FENCE),
    Material.CONCRETE: (Response.DIFFUSE, 0.25, 0.4, Label.FENCE),
    Material.CLOTHING: (Response.DIFFUSE, 0.1, 0.5, Label.PERSON),
    Material.TIRE: (Response.DIFFUSE, 0.03, 0.08, Label.CAR),
    Material.ASPHALT: (Response.DIFFUSE, 0.24, 0.36, Label.ROAD),
    Material.MARKING: (Response.RETROREFLECTIVE, 0.55, 0.8, Label.LANE_MARKING),
    Material.GRASS: (Response.VEGETATION, 0.25, 0.45, Label.TERRAIN),
    Material.PAVING: (Response.DIFFUSE, 0.3, 0.45, Label.SIDEWALK),
}

RESPONSE = np.array([_TABLE[m][0] for m in Material], dtype=np.uint8)  # tables indexed by material id
ALBEDO_RANGE = np.array([[_TABLE[m][1], _TABLE[m][2]] for m in Material], dtype=np.float32)
LABEL = np.array([_TABLE[m][3] for m in Material], dtype=np.uint16)


def albedo(material: Material | np.ndarray, u: np.ndarray) -> np.ndarray:
    """Albedo for uniform numbers `u` within the material's range."""
    lo, hi = ALBEDO_RANGE[np.asarray(material, dtype=np.int64)].T
    return (lo + np.asarray(u) * (hi - lo)).astype(np.float32)
