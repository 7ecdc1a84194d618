"""Town profiles: the numbers that make a world urban, suburban, a highway or a mix.

A profile fixes the road grid (block size, how the grid bends, how hilly the ground is), the road
cross-sections, how the ego car drives, how many agents move, and which *district* style each
block gets. A district style says what stands beside the road: facades, houses and yards, or open
country. `mixed` changes district along the route (a smooth field over the blocks).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

Range = tuple[float, float]


@dataclass(frozen=True)
class RoadStyle:
    """Cross-section of a grid line, from its centre outwards (symmetric)."""

    lanes_per_direction: tuple[int, ...]
    lane_probabilities: tuple[float, ...]
    lane_width: Range
    median_width: Range  # full width between the two directions; 0 for a painted centre line
    median_barrier: bool  # a concrete barrier on the median (highways)
    parking_probability: float  # a parking lane at the curb (where the block has curbs)
    parking_width: float
    sidewalk_width: Range
    curb_height: Range
    shoulder_width: Range  # asphalt beyond the last lane where the block has no curb
    centre_line_probability: float  # painted markings at all


@dataclass(frozen=True)
class DistrictStyle:
    """What a block holds; densities are per 100 m of block side unless said otherwise."""

    name: str
    curbs: bool  # raised sidewalks with curbs (towns) or open shoulders (country)
    cruise_speed: Range  # m/s
    stop_probability: float  # the ego car stops at the end of an edge in this district
    buildings: str  # "facades", "houses" or "none"
    building_width: Range
    building_gap_probability: float
    building_gap: Range
    setback: Range  # from the back of the sidewalk
    building_depth: Range
    floors: Range
    floor_height: float
    facade_detail_probability: float  # balconies and bays
    yard_boundary_probability: float  # wall, fence or hedge along the front of a lot
    street_tree_probability: float  # a row of trees along a block side
    street_tree_spacing: Range
    yard_trees: float
    bushes: float
    lamp_spacing: Range
    sign_probability: float  # per block corner
    parked_car_occupancy: float  # share of the parking lane taken
    country_trees: float  # scattered trees in a band beside the road (open country)
    country_band: Range  # metres from the road edge
    guard_rail_probability: float
    embankment: Range  # height of the ground beside the road (negative: a ditch)
    delineator_spacing: float = 0.0  # m between the white marker posts along the verge (0: none)
    embankment_flat_share: float = 0.3  # share of the country block sides left level with the road


@dataclass(frozen=True)
class DrivingStyle:
    straight_probability: float
    left_probability: float
    right_probability: float
    lateral_acceleration: float  # m/s^2 in curves and turns
    acceleration: float
    deceleration: float
    stop_wait: Range  # seconds
    lane_change_probability: float  # per edge, on roads with several lanes
    right_turn_radius: Range
    left_turn_radius: Range
    lane_change_length: Range = (40.0, 70.0)  # metres a lane change takes
    slowdowns_per_km: float = 0.0  # stop-and-go: slowdowns in traffic between intersections
    slowdown_speed: Range = (0.0, 0.0)  # m/s a slowdown brings the car to
    slowdown_stop_share: float = 0.0  # share of the slowdowns that stop the car instead
    slowdown_wait: Range = (0.0, 0.0)  # seconds at rest where a slowdown stops the car


@dataclass(frozen=True)
class AgentRates:
    """Expected counts at density 1; the --agents factor scales them all."""

    oncoming_per_100m: float
    crossing_per_intersection: float
    leader_probability: float  # per run of edges on one line
    follower_probability: float
    pedestrians_per_100m: float  # per side, where there are sidewalks
    cyclists_per_100m: float
    car_speed: Range
    truck_share: float


@dataclass(frozen=True)
class Profile:
    name: str
    block_size: Range  # spacing of the grid lines (u, v), metres
    line_jitter: float  # share of the block size a line may move
    bend_amplitude: float  # metres of the smooth warp that makes straight grid roads curve
    bend_wavelength: float
    terrain_amplitude: float  # metres
    terrain_wavelength: float
    road: RoadStyle
    driving: DrivingStyle
    agents: AgentRates
    districts: tuple[str, ...]  # one: every block; several: a smooth field picks one per block
    district_wavelength: float = 900.0


TOWN_ROAD = RoadStyle(
    lanes_per_direction=(1, 2),
    lane_probabilities=(0.8, 0.2),
    lane_width=(3.1, 3.5),
    median_width=(0.0, 0.0),
    median_barrier=False,
    parking_probability=0.6,
    parking_width=2.2,
    sidewalk_width=(3.0, 5.0),
    curb_height=(0.11, 0.16),
    shoulder_width=(0.4, 1.0),
    centre_line_probability=0.6,
)

SUBURBAN_ROAD = RoadStyle(
    lanes_per_direction=(1, 2),
    lane_probabilities=(0.65, 0.35),
    lane_width=(3.2, 3.6),
    median_width=(0.0, 0.0),
    median_barrier=False,
    parking_probability=0.4,
    parking_width=2.2,
    sidewalk_width=(2.2, 3.2),
    curb_height=(0.10, 0.15),
    shoulder_width=(0.5, 1.5),
    centre_line_probability=0.8,
)

HIGHWAY_ROAD = RoadStyle(
    lanes_per_direction=(2, 3),
    lane_probabilities=(0.4, 0.6),
    lane_width=(3.5, 3.75),
    median_width=(2.5, 4.0),
    median_barrier=True,
    parking_probability=0.0,
    parking_width=0.0,
    sidewalk_width=(0.0, 0.0),
    curb_height=(0.0, 0.0),
    shoulder_width=(2.5, 3.5),
    centre_line_probability=1.0,
)

DISTRICTS: dict[str, DistrictStyle] = {
    "urban": DistrictStyle(
        name="urban",
        curbs=True,
        cruise_speed=(7.0, 12.0),
        stop_probability=0.3,
        buildings="facades",
        building_width=(9.0, 30.0),
        building_gap_probability=0.25,
        building_gap=(1.5, 6.0),
        setback=(0.5, 5.0),
        building_depth=(10.0, 18.0),
        floors=(2, 7),
        floor_height=3.1,
        facade_detail_probability=0.5,
        yard_boundary_probability=0.25,
        street_tree_probability=0.6,
        street_tree_spacing=(8.0, 14.0),
        yard_trees=3.0,
        bushes=4.0,
        lamp_spacing=(22.0, 34.0),
        sign_probability=0.6,
        parked_car_occupancy=0.45,
        country_trees=0.0,
        country_band=(0.0, 0.0),
        guard_rail_probability=0.0,
        embankment=(0.0, 0.0),
    ),
    "suburban": DistrictStyle(
        name="suburban",
        curbs=True,
        cruise_speed=(10.0, 15.0),
        stop_probability=0.2,
        buildings="houses",
        building_width=(8.0, 14.0),
        building_gap_probability=0.9,
        building_gap=(4.0, 14.0),
        setback=(3.0, 10.0),
        building_depth=(8.0, 12.0),
        floors=(1, 3),
        floor_height=2.9,
        facade_detail_probability=0.2,
        yard_boundary_probability=0.65,
        street_tree_probability=0.4,
        street_tree_spacing=(10.0, 20.0),
        yard_trees=9.0,
        bushes=10.0,
        lamp_spacing=(30.0, 45.0),
        sign_probability=0.4,
        parked_car_occupancy=0.3,
        country_trees=0.0,
        country_band=(0.0, 0.0),
        guard_rail_probability=0.0,
        embankment=(0.0, 0.0),
    ),
    "rural": DistrictStyle(
        name="rural",
        curbs=False,
        cruise_speed=(14.0, 19.0),
        stop_probability=0.05,
        buildings="none",
        building_width=(0.0, 0.0),
        building_gap_probability=0.0,
        building_gap=(0.0, 0.0),
        setback=(0.0, 0.0),
        building_depth=(0.0, 0.0),
        floors=(0, 0),
        floor_height=3.0,
        facade_detail_probability=0.0,
        yard_boundary_probability=0.15,
        street_tree_probability=0.2,
        street_tree_spacing=(12.0, 30.0),
        yard_trees=0.0,
        bushes=3.0,
        lamp_spacing=(0.0, 0.0),
        sign_probability=0.3,
        parked_car_occupancy=0.0,
        country_trees=4.0,
        country_band=(4.0, 45.0),
        guard_rail_probability=0.2,
        embankment=(-1.0, 2.5),
    ),
    "highway": DistrictStyle(
        name="highway",
        curbs=False,
        cruise_speed=(20.0, 25.0),
        stop_probability=0.0,
        buildings="none",
        building_width=(0.0, 0.0),
        building_gap_probability=0.0,
        building_gap=(0.0, 0.0),
        setback=(0.0, 0.0),
        building_depth=(0.0, 0.0),
        floors=(0, 0),
        floor_height=3.0,
        facade_detail_probability=0.0,
        yard_boundary_probability=0.0,
        street_tree_probability=0.0,
        street_tree_spacing=(0.0, 0.0),
        yard_trees=0.0,
        bushes=8.0,
        lamp_spacing=(0.0, 0.0),
        sign_probability=0.2,
        parked_car_occupancy=0.0,
        country_trees=10.0,
        country_band=(4.0, 35.0),
        guard_rail_probability=0.7,
        embankment=(-1.5, 3.0),
        delineator_spacing=50.0,
    ),
}
# A road in a cutting: bare earth banks 3.5-5 m high on both sides, and nothing else beside it.
DISTRICTS["cutting"] = replace(
    DISTRICTS["highway"],
    name="cutting",
    bushes=0.0,
    sign_probability=0.0,
    country_trees=0.0,
    guard_rail_probability=0.0,
    embankment=(3.5, 5.0),
    delineator_spacing=0.0,
    embankment_flat_share=0.0,
)

TOWN_DRIVING = DrivingStyle(
    straight_probability=0.55,
    left_probability=0.2,
    right_probability=0.25,
    lateral_acceleration=2.2,
    acceleration=1.6,
    deceleration=2.4,
    stop_wait=(2.0, 6.0),
    lane_change_probability=0.3,
    right_turn_radius=(7.0, 9.0),
    left_turn_radius=(11.0, 15.0),
)

HIGHWAY_DRIVING = DrivingStyle(
    straight_probability=0.85,
    left_probability=0.05,
    right_probability=0.1,
    lateral_acceleration=2.5,
    acceleration=1.2,
    deceleration=2.0,
    stop_wait=(0.0, 0.0),
    lane_change_probability=0.5,
    right_turn_radius=(12.0, 16.0),
    left_turn_radius=(16.0, 22.0),
)

TOWN_AGENTS = AgentRates(
    oncoming_per_100m=1.6,
    crossing_per_intersection=1.5,
    leader_probability=0.45,
    follower_probability=0.45,
    pedestrians_per_100m=3.0,
    cyclists_per_100m=0.8,
    car_speed=(7.0, 13.0),
    truck_share=0.08,
)

SUBURBAN_AGENTS = AgentRates(
    oncoming_per_100m=1.0,
    crossing_per_intersection=0.8,
    leader_probability=0.35,
    follower_probability=0.35,
    pedestrians_per_100m=1.2,
    cyclists_per_100m=0.5,
    car_speed=(9.0, 15.0),
    truck_share=0.08,
)

HIGHWAY_AGENTS = AgentRates(
    oncoming_per_100m=1.2,
    crossing_per_intersection=0.3,
    leader_probability=0.6,
    follower_probability=0.6,
    pedestrians_per_100m=0.0,
    cyclists_per_100m=0.0,
    car_speed=(20.0, 28.0),
    truck_share=0.25,
)

PROFILES: dict[str, Profile] = {
    "urban": Profile(
        name="urban",
        block_size=(110.0, 95.0),
        line_jitter=0.2,
        bend_amplitude=6.0,
        bend_wavelength=380.0,
        terrain_amplitude=1.2,
        terrain_wavelength=320.0,
        road=TOWN_ROAD,
        driving=TOWN_DRIVING,
        agents=TOWN_AGENTS,
        districts=("urban",),
    ),
    "suburban": Profile(
        name="suburban",
        block_size=(150.0, 120.0),
        line_jitter=0.2,
        bend_amplitude=9.0,
        bend_wavelength=450.0,
        terrain_amplitude=2.5,
        terrain_wavelength=380.0,
        road=SUBURBAN_ROAD,
        driving=TOWN_DRIVING,
        agents=SUBURBAN_AGENTS,
        districts=("suburban",),
    ),
    "highway": Profile(
        name="highway",
        block_size=(2600.0, 2200.0),
        line_jitter=0.15,
        bend_amplitude=35.0,
        bend_wavelength=1900.0,
        terrain_amplitude=6.0,
        terrain_wavelength=1000.0,
        road=HIGHWAY_ROAD,
        driving=HIGHWAY_DRIVING,
        agents=HIGHWAY_AGENTS,
        districts=("highway",),
    ),
    "mixed": Profile(
        name="mixed",
        block_size=(140.0, 120.0),
        line_jitter=0.2,
        bend_amplitude=9.0,
        bend_wavelength=450.0,
        terrain_amplitude=2.5,
        terrain_wavelength=400.0,
        road=SUBURBAN_ROAD,
        driving=TOWN_DRIVING,
        agents=SUBURBAN_AGENTS,
        districts=("urban", "suburban", "rural"),
        district_wavelength=800.0,
    ),
}


# Degenerate geometry: the highway's long, gently bending roads in a cutting, where a local
# registration slides along the road.
PROFILES["corridor"] = replace(PROFILES["highway"], name="corridor", terrain_amplitude=1.0, districts=("cutting",))


DRIVING_STYLES = ("normal", "aggressive")


def _tighter(radii: Range, factor: float) -> Range:
    return (radii[0] * factor, radii[1] * factor)


def aggressive(style: DrivingStyle) -> DrivingStyle:
    """A hurried driver on the same roads: about 4 m/s^2 of acceleration and braking (the normal
    styles keep under 2.5, a comfortable ride) and of lateral acceleration in turns taken a
    quarter tighter, lane changes twice as often in half the distance, and stop-and-go traffic
    between intersections (five slowdowns a km, to at most 4 m/s, a third of them to a stop)."""
    return replace(
        style,
        lateral_acceleration=4.0,
        acceleration=4.0,
        deceleration=4.5,
        lane_change_probability=min(1.0, 2.0 * style.lane_change_probability),
        lane_change_length=(20.0, 35.0),
        right_turn_radius=_tighter(style.right_turn_radius, 0.75),
        left_turn_radius=_tighter(style.left_turn_radius, 0.75),
        slowdowns_per_km=5.0,
        slowdown_speed=(1.0, 4.0),
        slowdown_stop_share=1 / 3,
        slowdown_wait=(0.5, 3.0),
    )
