"""The volume toolkit VolumeFusion and Atlas share: their config parts (config), the scene's
views (views), the 2D feature extractor (features), voxel grids and back-projection (grid),
test bounds (bounds), chunks (chunks), the hourglass and Conv3d blocks (hourglass, conv3d),
and the TSDF head with its chunked inference and L_TSDF (tsdf_head). It knows no method."""
