"""Config of `skyplan assign`, `skyplan route` and `skyplan validate`."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from skyplan.config.base import Section


class RoutingConfig(Section):
    """Allocation, tour, collision-free path and sortie settings."""

    # allocation ---------------------------------------------------------------------
    drones: int | None = Field(
        None, ge=1, description="plan with this many drones: the first N of the fleet, or the "
        "fleet pattern repeated (clone k of A is A-k at A's airport); unset: the whole fleet")
    endurance_scale: float = Field(2.4, ge=0, description="'scale' of the paper's eq. 10")
    allocation: Literal["eq10", "ot", "compact"] = Field(
        "compact", description="'eq10': eq. 10 as the paper writes it (each viewpoint to its "
        "cheapest drone, no capacities); 'ot': eq. 10 transport with endurance capacities; "
        "'compact': then capacity-constrained clustering iterated with transport, so "
        "territories are contiguous")
    capacity_slack: float = Field(
        0.1, ge=0, le=10, description="eq. 10 capacities: share of work proportional to remaining "
        "endurance times (1 + this); the slack lets the distance/endurance cost decide")
    compact_iters: int = Field(8, ge=0, le=100, description="clustering/transport iterations")
    rebalance_iters: int = Field(
        6, ge=0, le=50, description="makespan re-balancing rounds (tour times -> new shares)")
    mass_neighbours: int = Field(
        2, ge=1, le=16, description="local travel estimate of a viewpoint's work: mean distance "
        "to this many nearest viewpoints, at cruise speed")
    estimate_lkh_max: int = Field(
        2000, ge=3, description="re-balancing estimates a share's tour with LKH-3 up to this many "
        "viewpoints, with a space-filling-curve order above (fast, same bias for all drones)")
    # tours ---------------------------------------------------------------------------
    tsp_max_trials: int = Field(100, ge=1, description="LKH-3 MAX_TRIALS per tour")
    tsp_runs: int = Field(1, ge=1, le=50, description="LKH-3 RUNS per tour")
    tsp_matrix_max: int = Field(
        2500, ge=3, description="largest tour solved with an explicit cost matrix (collision-"
        "free lengths and turning time); larger tours use 3D coordinates, then repair")
    lazy_iters: int = Field(
        8, ge=1, le=100, description="rounds of 'solve, check the tour's edges, re-cost blocked'")
    # collision-free paths ------------------------------------------------------------
    path_stride_voxels: int = Field(
        2, ge=1, le=16, description="roadmap lattice step in occupancy voxels")
    path_max_nodes: int = Field(
        1_000_000, ge=1000, description="coarsen the lattice until it has at most this many nodes")
    check_step_m: float = Field(
        0.0, ge=0, description="sampling step of the dense segment check; 0: voxel/4")
    # sorties and take-off --------------------------------------------------------------
    takeoff_height_m: float = Field(
        6.0, gt=0, le=500, description="vertical climb above the airport before flying out")
    battery_swap_s: float = Field(120.0, ge=0, description="airport time to swap a battery")
