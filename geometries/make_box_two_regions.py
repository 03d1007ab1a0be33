"""Write box_two_regions_v22.msh: a 3D MSH 2.2 test mesh made without Gmsh.

A 2 x 1 x 1 mm box glued from two 1 mm cubes (volume groups ``tissue`` x < 1 mm and
``medium``), surfaces ``cold`` (x = 0), ``warm`` (x = 2 mm) and ``wall`` (the rest; the
interface between the cubes is not written), meshed by Netgen (maxh 0.5 mm: 56 tetrahedra)
and written by meshio. Run: ``python geometries/make_box_two_regions.py``.
"""

from pathlib import Path

import meshio
import numpy as np
from netgen import occ
from ngsolve import BND, VOL, Mesh

L = 1e-3
shape = occ.Glue([occ.Box(occ.Pnt(0, 0, 0), occ.Pnt(L, L, L)),
                  occ.Box(occ.Pnt(L, 0, 0), occ.Pnt(2 * L, L, L))])
for face in shape.faces:
    c = face.center
    at_interface = abs(c.x - L) < 1e-9 and abs(c.y - L / 2) < 1e-9 and abs(c.z - L / 2) < 1e-9
    face.name = "interface" if at_interface else "wall"
shape.faces.Min(occ.X).name = "cold"
shape.faces.Max(occ.X).name = "warm"
shape.solids[0].name, shape.solids[1].name = "tissue", "medium"
mesh = Mesh(occ.OCCGeometry(shape).GenerateMesh(maxh=0.5e-3))

surfaces = sorted(set(mesh.GetBoundaries()) - {"", "interface"})
volumes = sorted(set(mesh.GetMaterials()))
tris, tri_tags, tets, tet_tags = [], [], [], []
for el in mesh.Elements(BND):
    name = mesh.GetBoundaries()[el.index]
    if name in surfaces:
        tris.append([v.nr for v in el.vertices])
        tri_tags.append(1 + surfaces.index(name))
for el in mesh.Elements(VOL):
    tets.append([v.nr for v in el.vertices])
    tet_tags.append(101 + volumes.index(mesh.GetMaterials()[el.index]))
names = {n: np.array([1 + i, 2]) for i, n in enumerate(surfaces)}
names.update({n: np.array([101 + i, 3]) for i, n in enumerate(volumes)})
out = meshio.Mesh(np.array([v.point for v in mesh.vertices]),
                  [("triangle", np.array(tris)), ("tetra", np.array(tets))],
                  cell_data={"gmsh:physical": [np.array(tri_tags), np.array(tet_tags)],
                             "gmsh:geometrical": [np.array(tri_tags), np.array(tet_tags)]},
                  field_data=names)
meshio.write(Path(__file__).with_name("box_two_regions_v22.msh"), out, file_format="gmsh22",
             binary=False)
print(f"{len(tets)} tetrahedra, {len(tris)} surface triangles")
