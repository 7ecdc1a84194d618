"""The `simulate` command."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app, split_values
from ..errors import ConfigError

PROFILE_HELP = (
    "urban (facades, parked cars, trees, poles), suburban (houses and yards), "
    "highway (little beside the road, like KITTI 01), corridor (a road between bare banks: degenerate "
    "geometry) or mixed (changes along the route)"
)


def parse_number(text: str, option: str, kind: type, minimum: float | None = None):
    """`text` as an int or float for `option`, or a one-line error."""
    try:
        value = kind(text)
    except ValueError:
        raise ConfigError(f"{option}: '{text}' is not {'an integer' if kind is int else 'a number'}") from None
    if minimum is not None and value < minimum:
        raise ConfigError(f"{option}: must be at least {minimum:g}, got {text}")
    return value


def sequence_names(values: list[str] | None) -> list[str]:
    names = []
    for value in split_values(values) or ["00"]:
        if not value.isdigit():
            raise ConfigError(f"--sequences: '{value}' is not a sequence number (like 00 or 7)")
        names.append(f"{int(value):02d}")
    if len(set(names)) != len(names):
        raise ConfigError(f"--sequences: {' '.join(names)} names a sequence twice")
    return names


@app.command()
def simulate(
    out: Path = typer.Argument(
        ..., help="output root: OUT/sequences/NN/{velodyne,calib.txt,times.txt}, OUT/poses/NN.txt"
    ),
    sequences: list[str] | None = typer.Option(
        None, "--sequences", help="sequence numbers to make (default 00); each has its own world"
    ),
    frames: str = typer.Option(
        "800",
        "--frames",
        metavar="N",
        help="sweeps per sequence at 10 Hz (>= 2); a longer run starts with the same sweeps",
    ),
    seed: str = typer.Option(
        "7", "--seed", metavar="INT", help="the world of a sequence depends on (seed, sequence) only"
    ),
    profile: str = typer.Option("urban", "--profile", help=PROFILE_HELP),
    driving: str = typer.Option(
        "normal",
        "--driving",
        help="normal, or aggressive: about 4 m/s^2 of braking and acceleration, sharp turns, quick lane "
        "changes and stop-and-go traffic",
    ),
    drops: str = typer.Option(
        "0",
        "--drops",
        metavar="N",
        help="lose 1-5 sweeps after a written one, N times in 100 (times.txt shows the gaps)",
    ),
    start_speed: str = typer.Option(
        "0",
        "--start-speed",
        metavar="M/S",
        help="take the first sweep when the car first drives this fast (KITTI 00 starts at 8.6); 0: at rest",
    ),
    start_turn: str = typer.Option(
        "0",
        "--start-turn",
        metavar="DEG/S",
        help="and when it turns at least this fast (KITTI 01 starts at 26 on a ramp); 0: any heading",
    ),
    agents: str = typer.Option(
        "1.0",
        "--agents",
        metavar="DENSITY",
        help="density of moving cars, cyclists and pedestrians (0: a static world)",
    ),
    azimuth_step: str = typer.Option(
        "0.172",
        "--azimuth-step",
        metavar="DEG",
        help="degrees between beam columns (0.172: ~120k points a sweep, as KITTI)",
    ),
    noise: str = typer.Option("0.02", "--noise", metavar="M", help="range noise sigma in metres"),
    distortion: bool = typer.Option(
        True,
        "--distortion/--no-distortion",
        help="raw sweeps as the sensor records them on a moving car (each column from its own pose), "
        "with per-point times in sequences/NN/point_times/NNNNNN.npy; off: motion-compensated sweeps",
    ),
    compensated: bool = typer.Option(
        False,
        "--compensated",
        help="compensate the distortion with the true motion, as KITTI did with its GPS/IMU (no point times)",
    ),
    intrinsics: bool = typer.Option(
        True, "--intrinsics/--no-intrinsics", help="per-laser elevation, azimuth and range errors, one draw per seed"
    ),
    laser_offsets: bool = typer.Option(
        True,
        "--laser-offsets/--no-laser-offsets",
        help="each laser starts 0.1-0.2 m above the sensor's axis, as on a real HDL-64E (measured on KITTI)",
    ),
    rough_surfaces: bool = typer.Option(
        True, "--rough-surfaces/--no-rough-surfaces", help="a fixed relief of mm to cm on every static surface"
    ),
    noisy_foliage: bool = typer.Option(
        True, "--noisy-foliage/--no-noisy-foliage", help="beams stop deep in crowns whose leaves move between sweeps"
    ),
    mixed_returns: bool = typer.Option(
        True, "--mixed-returns/--no-mixed-returns", help="beams straddling a depth edge read a range in between"
    ),
    vertical_error: str = typer.Option(
        "0",
        "--vertical-error",
        metavar="DEG",
        help="write every elevation this much too low, as KITTI's sweeps are (0.22)",
    ),
    ideal: bool = typer.Option(
        False,
        "--ideal",
        help="an exact sensor: every effect above off but an explicit --vertical-error (range noise and dropout stay)",
    ),
    labels: bool = typer.Option(
        False,
        "--labels",
        help="write SemanticKITTI-style labels to sequences/NN/labels/NNNNNN.label (moving agents: 252-258)",
    ),
    flat: bool = typer.Option(False, "--flat", help="flat ground and no suspension motion"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace sequences that OUT already holds"),
):
    """Simulate a Velodyne HDL-64E driving through procedural towns: KITTI layout, exact ground truth.

    Sweeps are raw by default, as a real sensor on a moving car records them: skewed by the motion within the
    revolution, with per-laser errors and offsets, rough surfaces, moving foliage and mixed returns
    (docs/simulator.md). The pose written for a sweep is the LiDAR pose when its beams face forward. Sweeps
    stream to disk, and the world is generated in tiles along the route and dropped behind it, so memory stays
    flat for sequences of any length.
    """
    names = sequence_names(sequences)
    n_frames = parse_number(frames, "--frames", int)
    if n_frames < 2:
        raise ConfigError(f"--frames: a sequence needs at least 2 sweeps, got {frames}")
    seed_value = parse_number(seed, "--seed", int)

    from tqdm import tqdm  # after the checks that need no simulator, which loads torch

    from ..output_folder import writable_folder
    from ..simulation import PROFILES, SensorConfig, SimulationConfig, refuse_existing, write_sequence

    if profile not in PROFILES:
        raise ConfigError(f"--profile: unknown profile '{profile}' (choose from {', '.join(PROFILES)})")
    basics = {
        "azimuth_step_deg": parse_number(azimuth_step, "--azimuth-step", float),
        "range_noise": parse_number(noise, "--noise", float, 0.0),
        "vertical_error_deg": parse_number(vertical_error, "--vertical-error", float),
    }
    if ideal:  # every effect off; a vertical error given with it stays (an exact sensor, written as KITTI's)
        sensor = SensorConfig.ideal(**basics)
    else:
        effects = {
            "distortion": distortion,
            "compensated": compensated,
            "intrinsics": intrinsics,
            "laser_offsets": laser_offsets,
            "rough_surfaces": rough_surfaces,
            "noisy_foliage": noisy_foliage,
            "mixed_returns": mixed_returns,
        }
        sensor = SensorConfig(**basics, **effects)
    config = SimulationConfig(
        profile=profile,
        driving=driving,
        drops=parse_number(drops, "--drops", float, 0.0),
        start_speed=parse_number(start_speed, "--start-speed", float, 0.0),
        start_turn=parse_number(start_turn, "--start-turn", float, 0.0),
        agents=parse_number(agents, "--agents", float, 0.0),
        sensor=sensor,
        terrain=not flat,
        suspension=not flat,
    )
    writable_folder(out, "OUT")
    refuse_existing(out, names, overwrite)
    typer.echo(f"sensor: {', '.join(sensor.effects_on()).replace('_', ' ') or 'exact (--ideal)'}")
    for name in names:
        with tqdm(total=n_frames, desc=f"sequence {name}", unit="sweep", disable=None, leave=False) as bar:
            summary = write_sequence(
                out, name, n_frames, seed_value, config, overwrite=overwrite, labels=labels, progress=bar.update
            )
        typer.echo(
            f"sequence {name}: {summary.frames} sweeps, {summary.mean_points / 1000:.1f}k points a sweep, "
            f"{summary.path_length:.0f} m driven, {summary.frames / summary.seconds:.1f} sweeps/s "
            f"-> {out / 'sequences' / name}"
        )
