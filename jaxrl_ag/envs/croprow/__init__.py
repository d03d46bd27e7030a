"""The crop-row robot: procedural field, 1081-beam LiDAR, TerraSentia-like robot (MJX or planar)."""
