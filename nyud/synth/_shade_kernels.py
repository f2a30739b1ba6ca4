"""numba kernel of :func:`nyud.synth.render.shade`: albedo pattern and lighting in one pass per pixel.

The formulas are those of :func:`nyud.synth.render.shade_reference` (the NumPy/OpenCV version,
kept as the reference and for the bench's obvious path): tri-planar texture coordinates
``(s, t)`` / scale in float32 as there (so a plank or tile boundary falls on the same pixels), the
patterns and the light in float64, rounded to float32 once at the end. ``tests/test_synth_raster.py``
bounds the difference between the two.
"""

from __future__ import annotations

import numba
import numpy as np

# pattern codes: index in nyud.synth.render._PATTERNS
_PLANKS, _TILES, _GRAIN, _STRIPES, _FABRIC = 1, 2, 3, 4, 5


@numba.njit(cache=True, nogil=True, inline="always")
def _hash01(a, b, seed):  # pragma: no cover - compiled
    """render._hash01 for one lattice point (int64 arithmetic wraps as NumPy's does)."""
    h = (np.int64(a) * np.int64(73856093)) ^ (np.int64(b) * np.int64(19349663)) ^ (np.int64(seed) * np.int64(83492791))
    h = (h ^ (h >> np.int64(13))) * np.int64(1274126177)
    return np.float64(np.float32((h ^ (h >> np.int64(16))) & np.int64(0xFFFF)) / np.float32(65536.0))


@numba.njit(cache=True, nogil=True, boundscheck=False)
def shade_pixels(ids, z, rays, inv_norm, raw_normals, sign, centre, albedo, albedo2, pattern, scale, specular,
                 emissive, light, colour, intensity, ambient, out):  # pragma: no cover - compiled
    """``out[i, j]`` = linear radiance of each pixel's hit (0 where nothing is hit)."""
    h, w = ids.shape
    lx, ly, lz = light[0], light[1], light[2]
    for i in range(h):
        for j in range(w):
            k = ids[i, j]
            if k == 0:
                out[i, j, 0] = 0.0
                out[i, j, 1] = 0.0
                out[i, j, 2] = 0.0
                continue
            zz = z[i, j]
            # the hit point as Hits.points computes it (float32)
            px = rays[i, j, 0] * zz + centre[0]
            py = rays[i, j, 1] * zz + centre[1]
            pz = rays[i, j, 2] * zz + centre[2]
            nx, ny, nz = raw_normals[i, j, 0], raw_normals[i, j, 1], raw_normals[i, j, 2]
            r, g, b = np.float64(albedo[k, 0]), np.float64(albedo[k, 1]), np.float64(albedo[k, 2])
            pat = pattern[k]
            if _PLANKS <= pat <= _FABRIC:
                anx, any_, anz = abs(nx), abs(ny), abs(nz)
                ax = 0 if (anx >= any_ and anx >= anz) else (1 if any_ >= anz else 2)
                s = (pz if ax == 0 else px) / scale[k]
                t = (pz if ax == 1 else py) / scale[k]
                s64, t64 = np.float64(s), np.float64(t)
                mix = -1.0
                amount = -1.0
                if pat == _PLANKS:
                    board = np.floor(s)
                    mix = _hash01(board, np.floor(t / np.float32(8.0)), 1)
                    grain = 0.06 * np.sin(t64 * 9.0 + 2.0 * np.sin(s64 * 3.0 + board))
                    amount = (1.0 + grain) * (0.6 if (s - board) < np.float32(0.04) else 1.0)
                elif pat == _TILES:
                    fs, ft = np.floor(s), np.floor(t)
                    parity = (fs + ft) - 2.0 * np.floor((fs + ft) / 2.0)
                    edge = (s - fs) < np.float32(0.03) or (t - ft) < np.float32(0.03)
                    mix = 1.0 if edge else parity * 0.3
                elif pat == _GRAIN:
                    mix = 0.35 * (0.5 + 0.5 * np.sin(s64 * 2.0 + 1.5 * np.sin(t64 * 0.3)))
                elif pat == _STRIPES:
                    mix = 1.0 if np.sin(s64 * np.pi) > 0.3 else 0.0
                else:
                    amount = 0.85 + 0.3 * _hash01(np.floor(s), np.floor(t), 2)
                if mix >= 0.0:
                    r += (albedo2[k, 0] - r) * mix
                    g += (albedo2[k, 1] - g) * mix
                    b += (albedo2[k, 2] - b) * mix
                if amount >= 0.0:
                    r, g, b = r * amount, g * amount, b * amount
            tx, ty, tz = lx - px, ly - py, lz - pz
            dist2 = tx * tx + ty * ty + tz * tz
            inv_dist = 1.0 / (np.sqrt(dist2) + 1e-9)
            sg = sign[i, j]
            ndl = (nx * tx + ny * ty + nz * tz) * inv_dist * sg
            falloff = intensity / (1.0 + 0.08 * dist2)
            field = ambient + falloff * max(ndl, 0.0)
            outr, outg, outb = r * field * colour[0], g * field * colour[1], b * field * colour[2]
            spec = specular[k]
            if spec > 0:
                # Blinn-Phong: h = l/|l| - d/|d|, (n . h / |h|)^40
                inv = inv_norm[i, j]
                hx = tx * inv_dist - rays[i, j, 0] * inv
                hy = ty * inv_dist - rays[i, j, 1] * inv
                hz = tz * inv_dist - rays[i, j, 2] * inv
                ndh = (nx * hx + ny * hy + nz * hz) * sg / (np.sqrt(hx * hx + hy * hy + hz * hz) + 1e-9)
                ndh = max(ndh, 0.0)
                ndh8 = ndh * ndh
                ndh8 *= ndh8
                ndh8 *= ndh8
                ndh40 = ndh8 * ndh8
                ndh40 *= ndh40
                ndh40 *= ndh8
                amount = spec * falloff * ndh40
                outr += amount * colour[0]
                outg += amount * colour[1]
                outb += amount * colour[2]
            glow = emissive[k]
            if glow > 0:
                outr += r * glow
                outg += g * glow
                outb += b * glow
            out[i, j, 0] = outr
            out[i, j, 1] = outg
            out[i, j, 2] = outb
