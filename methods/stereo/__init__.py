"""Classical stereo shared by the classical methods (planesweep-tsdf, colmap)."""
