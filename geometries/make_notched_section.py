"""Write notched_section.step: a planar tissue section with a rounded notch (Netgen OCC).

An 8 x 4 mm rectangle (X_1 x X_2, from the origin) with a semicircular notch of radius
1 mm cut into the middle of its top edge. The STEP file holds one face, which Netgen
meshes in 2D; its named edges are the mesh's boundaries: ``left`` (X_1 = 0), ``right``
(X_1 = 8 mm), ``bottom`` (X_2 = 0), ``top`` (the two straight pieces of X_2 = 4 mm) and
``notch`` (the arc). ``notebooks/own_sample.ipynb`` meshes it. Run:
``python geometries/make_notched_section.py``.
"""

from pathlib import Path

from netgen import occ

LX, LY = 8e-3, 4e-3  # the section [m]
R = 1e-3  # the notch's radius [m]

face = occ.WorkPlane().Rectangle(LX, LY).Face() - occ.WorkPlane().MoveTo(
    LX / 2, LY).Circle(R).Face()
for edge in face.edges:
    c = edge.center  # the arc's centre of mass lies below X_2 = LY, off the straight edges
    straight = {"left": abs(c.x) < 1e-9, "right": abs(c.x - LX) < 1e-9,
                "bottom": abs(c.y) < 1e-9, "top": abs(c.y - LY) < 1e-9}
    edge.name = next((name for name, hit in straight.items() if hit), "notch")
face.name = "tissue"
out = Path(__file__).with_name("notched_section.step")
face.WriteStep(str(out))
names = sorted({e.name for e in occ.OCCGeometry(str(out)).shape.edges})
print(f"{out.name}: edges {names}")
