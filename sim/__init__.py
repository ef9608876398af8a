"""climbgen's host side: builds, co-simulation, benchmarks."""
