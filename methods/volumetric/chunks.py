"""Overlapping chunks of a grid for test-time inference in bounded memory."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Chunk:
    """One chunk: `box` (slices into the scene grid) of the chunk with its overlap, `core`
    (slices into the scene grid) that this chunk writes, and `core_in_chunk` (the same
    voxels as slices into the chunk)."""

    box: tuple[slice, slice, slice]
    core: tuple[slice, slice, slice]
    core_in_chunk: tuple[slice, slice, slice]


def chunks(shape: tuple[int, int, int], chunk_voxels: int, overlap: int, align: int = 4) -> list[Chunk]:
    """Cover a grid with chunks of at most chunk_voxels per axis whose cores tile it
    exactly once; each chunk extends its core by `overlap` voxels on each side (clipped to
    the grid), so that a network's output near a core's border sees context. An axis that
    fits in chunk_voxels is one span (a grid that fits is one chunk: nothing to stitch).
    Chunk starts fall on multiples of `align` (the hourglass's 2 stride-2 levels), so a
    chunk's coarse lattice is the whole grid's: with a normalisation that does not depend
    on the chunk (BatchNorm at test time) and overlap >= the receptive field, chunked
    output equals the whole grid's."""
    if chunk_voxels <= 2 * overlap:
        raise ValueError(f"chunk_voxels ({chunk_voxels}) must exceed twice chunk_overlap ({overlap})")
    overlap = -(-overlap // align) * align
    core = max((chunk_voxels - 2 * overlap) // align * align, align)
    per_axis = []
    for n in shape:
        if n <= chunk_voxels:
            per_axis.append([(slice(0, n), slice(0, n), slice(0, n))])
            continue
        spans = []
        for start in range(0, n, core):
            stop = min(start + core, n)
            lo, hi = max(start - overlap, 0), min(stop + overlap, n)
            spans.append((slice(lo, hi), slice(start, stop), slice(start - lo, stop - lo)))
        per_axis.append(spans)
    out = []
    for sx in per_axis[0]:
        for sy in per_axis[1]:
            for sz in per_axis[2]:
                out.append(Chunk((sx[0], sy[0], sz[0]), (sx[1], sy[1], sz[1]), (sx[2], sy[2], sz[2])))
    return out


def scene_chunks(shape: tuple[int, int, int], volume) -> list[Chunk]:
    """The overlapping test-time chunks of a grid of `shape` (a VolumeConfig's chunk_voxels
    and chunk_overlap)."""
    return chunks(shape, volume.chunk_voxels, volume.chunk_overlap)
