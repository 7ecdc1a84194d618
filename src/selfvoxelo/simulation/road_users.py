"""Meshes of cars, trucks, cyclists and pedestrians, many at once (parked cars and moving agents).

Each is a handful of boxes: a car is a body, a tapered glass cabin with a roof and its wheels; a truck a cab
and a cargo box; a cyclist a bicycle and a rider; a pedestrian two legs (swinging with the walk
phase), a torso and a head. All take world-frame centres (ground point), base heights and yaws.
"""

from __future__ import annotations

import numpy as np

from .materials import Label, Material
from .primitives import MeshPart, boxes


def _offset(centre, yaw, forward, left):
    c, s = np.cos(yaw), np.sin(yaw)
    return centre + np.stack([c * forward - s * left, s * forward + c * left], -1)


def car_meshes(
    centre: np.ndarray,
    z: np.ndarray,
    yaw: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    height: np.ndarray,
    paint: np.ndarray,
    label: int | None = None,
    instance: np.ndarray | None = None,
) -> MeshPart:
    centre = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    if len(centre) == 0:
        return MeshPart.empty()
    body_h = 0.55 * height - 0.3
    zeros = np.zeros(len(centre))
    lab = (lambda m: None) if label is None else (lambda m: label)  # noqa: E731
    cabin_h = height - 0.3 - body_h - 0.06
    cabin_centre = _offset(centre, yaw, -0.05 * length, zeros)
    parts = [
        boxes(
            centre,
            z + 0.3,
            np.stack([length, width, body_h], 1),
            yaw,
            Material.CAR_PAINT,
            paint,
            label=lab(Material.CAR_PAINT),
            instance=instance,
        ),
        boxes(
            cabin_centre,
            z + 0.3 + body_h,
            np.stack([0.55 * length, 0.92 * width, cabin_h], 1),
            yaw,
            Material.GLASS,
            0.06,
            label=lab(Material.GLASS),
            instance=instance,
            top_scale=(0.75, 0.85),
        ),
        boxes(
            cabin_centre,
            z + 0.3 + body_h + cabin_h,
            np.stack([0.41 * length, 0.78 * width, np.full(len(centre), 0.06)], 1),
            yaw,
            Material.CAR_PAINT,
            paint,
            label=lab(Material.CAR_PAINT),
            instance=instance,
        ),
    ]
    for fx in (-0.33, 0.33):  # each axle's pair of wheels as one box: its sides are the tyres
        parts.append(
            boxes(
                _offset(centre, yaw, fx * length, zeros),
                z,
                np.stack([np.full(len(centre), 0.62), 0.84 * width + 0.22, np.full(len(centre), 0.62)], 1),
                yaw,
                Material.TIRE,
                0.05,
                label=lab(Material.TIRE),
                instance=instance,
            )
        )
    return MeshPart.concatenate(parts)


def truck_meshes(centre, z, yaw, length, paint, instance=None) -> MeshPart:
    centre = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    if len(centre) == 0:
        return MeshPart.empty()
    zeros = np.zeros(len(centre))
    cargo = length - 2.3
    parts = [
        boxes(
            _offset(centre, yaw, -1.15, zeros),
            z + 0.5,
            np.stack([cargo, np.full_like(cargo, 2.5), np.full_like(cargo, 3.3)], 1),
            yaw,
            Material.CAR_PAINT,
            paint,
            label=Label.MOVING_TRUCK,
            instance=instance,
        ),
        boxes(
            _offset(centre, yaw, 0.5 * length - 1.1, zeros),
            z + 0.5,
            np.array([2.1, 2.45, 2.4]),
            yaw,
            Material.CAR_PAINT,
            paint,
            label=Label.MOVING_TRUCK,
            instance=instance,
        ),
        boxes(
            _offset(centre, yaw, 0.5 * length - 0.9, zeros),
            z + 1.6,
            np.array([1.0, 2.3, 1.1]),
            yaw,
            Material.GLASS,
            0.06,
            label=Label.MOVING_TRUCK,
            instance=instance,
        ),
    ]
    for fx in (-0.35, 0.0, 0.38):
        parts.append(
            boxes(
                _offset(centre, yaw, fx * length, zeros),
                z,
                np.array([1.0, 2.3, 0.95]),
                yaw,
                Material.TIRE,
                0.05,
                label=Label.MOVING_TRUCK,
                instance=instance,
            )
        )
    return MeshPart.concatenate(parts)


def cyclist_meshes(centre, z, yaw, clothing, instance=None) -> MeshPart:
    centre = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    if len(centre) == 0:
        return MeshPart.empty()
    zeros = np.zeros(len(centre))
    label = Label.MOVING_BICYCLIST
    return MeshPart.concatenate(
        [
            boxes(
                centre, z + 0.05, np.array([1.75, 0.08, 0.95]), yaw, Material.POLE, 0.3, label=label, instance=instance
            ),
            boxes(
                _offset(centre, yaw, -0.1, zeros),
                z + 0.95,
                np.array([0.45, 0.4, 0.65]),
                yaw,
                Material.CLOTHING,
                clothing,
                label=label,
                instance=instance,
            ),
            boxes(
                _offset(centre, yaw, 0.05, zeros),
                z + 1.6,
                np.array([0.24, 0.22, 0.26]),
                yaw,
                Material.CLOTHING,
                0.25,
                label=label,
                instance=instance,
            ),
        ]
    )


def pedestrian_meshes(centre, z, yaw, height, clothing, phase, instance=None) -> MeshPart:
    """Walkers of `height`; `phase` (radians) swings the legs."""
    centre = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    if len(centre) == 0:
        return MeshPart.empty()
    scale = np.asarray(height) / 1.75
    swing = 0.22 * np.sin(phase) * scale
    zeros = np.zeros(len(centre))
    label = Label.MOVING_PERSON
    leg = np.stack([0.15 * scale, 0.15 * scale, 0.85 * scale], 1)
    return MeshPart.concatenate(
        [
            boxes(
                _offset(centre, yaw, swing, np.full(len(centre), 0.1)),
                z,
                leg,
                yaw,
                Material.CLOTHING,
                clothing,
                label=label,
                instance=instance,
            ),
            boxes(
                _offset(centre, yaw, -swing, np.full(len(centre), -0.1)),
                z,
                leg,
                yaw,
                Material.CLOTHING,
                clothing,
                label=label,
                instance=instance,
            ),
            boxes(
                centre,
                z + 0.85 * scale,
                np.stack([0.28 * scale, 0.46 * scale, 0.62 * scale], 1),
                yaw,
                Material.CLOTHING,
                clothing,
                label=label,
                instance=instance,
            ),
            boxes(
                _offset(centre, yaw, zeros, zeros),
                z + 1.49 * scale,
                np.stack([0.2 * scale, 0.18 * scale, 0.26 * scale], 1),
                yaw,
                Material.CLOTHING,
                0.3,
                label=label,
                instance=instance,
            ),
        ]
    )
