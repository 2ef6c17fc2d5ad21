"""VolumeFusion (ICCV 2021): stage-1 MVS with the overlapping mask, stage-2 volumetric
depth fusion with PosedConv and a TSDF head."""
