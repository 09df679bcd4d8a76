"""Opens VTK files written by `mudcrack export-vtk` with meshio, as ParaView users' scripts
would: python3 check_vtk.py FILE PARTICLES [FILE PARTICLES ...]. Each file must hold at least
PARTICLES points with the point data radius/id/fixed/velocity and line cells with the cell data
normal_force/shear_force/gap/state/kind."""
import sys

import meshio

args = sys.argv[1:]
assert args and len(args) % 2 == 0, "expected pairs of FILE PARTICLES"
for path, particles in zip(args[::2], args[1::2]):
    particles = int(particles)
    mesh = meshio.read(path)
    assert len(mesh.points) >= particles, (path, len(mesh.points), particles)
    for name in ("radius", "id", "fixed", "velocity"):
        assert name in mesh.point_data, (path, name, list(mesh.point_data))
    radius = mesh.point_data["radius"].ravel()
    assert (radius[:particles] > 0).all(), path
    ids = mesh.point_data["id"].ravel()
    assert sorted(int(i) for i in ids[:particles]) == list(range(particles)), path
    lines = [c for c in mesh.cells if c.type == "line"]
    assert lines and sum(len(c.data) for c in lines) > 0, (path, mesh.cells)
    for name in ("normal_force", "shear_force", "gap", "state", "kind"):
        assert name in mesh.cell_data, (path, name, list(mesh.cell_data))
print(f"meshio read {len(args) // 2} VTK files")
