"""The sweeps and profiles that decided a setting the library now has (see ../README.md)."""
