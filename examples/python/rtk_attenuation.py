"""vkem's attenuated projector against RTK's (the itk-rtk wheel:
JosephForwardAttenuatedProjectionImageFilter, parallel beam with SDD = 0)
and against the exact attenuated line integrals, on the same voxels:
`python examples/python/rtk_attenuation.py` (needs `pip install itk-rtk`).

The scene is a ball of activity inside a ball of water, both centred on
the rotation axis, so that every view and both detector axes see the same
thing whatever each program's angle and axis conventions; what differs is
the discretisation: vkem weighs each voxel by its transmission from its
centre (the chord model), RTK interpolates activity and mu trilinearly
along the ray (Joseph) and attenuates each step."""

import itk
import numpy as np
from itk import RTK as rtk

import vkem

n, views, r_act, r_mu, mu0 = 48, 8, 0.5, 0.8, 1.5
g = vkem.Geometry(views, detector=(n, n))
lat = vkem.Lattice.cc(geometry=g)
xyz = lat.positions()
r = np.sqrt((xyz**2).sum(axis=-1))
activity = (r <= r_act).astype(np.float32)
mu = np.where(r <= r_mu, mu0, 0.0).astype(np.float32)
ours = vkem.Projector(g, lat, attenuation=mu).forward(activity)
plain = vkem.Projector(g, lat).forward(activity)

# RTK on the same voxels and detector pixels.
h = lat.spacing
Image = itk.Image[itk.F, 3]


def image(array):
    im = itk.image_from_array(np.ascontiguousarray(array))
    im.SetSpacing([h, h, h])
    im.SetOrigin(list(lat.origin))
    return im


geometry = rtk.ThreeDCircularProjectionGeometry.New()
for angle in np.linspace(0.0, 360.0, views, endpoint=False):
    geometry.AddProjection(1000.0, 0.0, float(angle))
source = rtk.ConstantImageSource[Image].New()
pitch = g.pixel_size[0]
source.SetOrigin([-(n - 1) * pitch / 2, -(n - 1) * pitch / 2, 0.0])
source.SetSpacing([pitch, pitch, 1.0])
source.SetSize([n, n, views])
source.SetConstant(0.0)
joseph = rtk.JosephForwardAttenuatedProjectionImageFilter[Image, Image].New()
joseph.SetInput(0, source.GetOutput())
joseph.SetInput(1, image(activity))
joseph.SetInput(2, image(mu))
joseph.SetGeometry(geometry)
joseph.Update()
theirs = itk.array_from_image(joseph.GetOutput())  # [views][v][u]

# The exact answer for the continuous balls: a ray at distance s from the
# centre crosses water for 2 sqrt(r_mu^2 - s^2) and activity for 2 sqrt(r_act^2 - s^2).
u = (np.arange(n) - (n - 1) / 2) * pitch
s2 = u[None, :] ** 2 + u[:, None] ** 2
half_act = np.sqrt(np.clip(r_act**2 - s2, 0, None))
half_mu = np.sqrt(np.clip(r_mu**2 - s2, 0, None))
# Activity on [-a, a] along the ray, water on [-w, w], detector at +w:
# integral of exp(-mu0 (w - t)) over [-a, a].
exact = np.exp(-mu0 * (half_mu - half_act)) * (1 - np.exp(-2 * mu0 * half_act)) / mu0

seen = exact > 0.2 * exact.max()
for name, p in (("vkem", ours), ("RTK", theirs)):
    rel = np.abs(p - exact[None]) / np.where(seen, exact, 1)[None]
    print(f"{name:5s} against the exact balls: mean {rel[:, seen].mean():.4f}, worst {rel[:, seen].max():.4f}")
rel = np.abs(ours - theirs) / np.where(seen[None], theirs, 1)
print(f"vkem against RTK:           mean {rel[:, seen].mean():.4f}, worst {rel[:, seen].max():.4f}")
print(f"(without attenuation vkem is {np.abs(plain - theirs)[:, seen].mean() / theirs[:, seen].mean():.3f} off RTK's)")
