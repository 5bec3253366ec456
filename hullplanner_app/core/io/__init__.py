"""Reading and writing clouds and meshes by file format (PLY, OBJ, STL, PCD, XYZ, LAS/LAZ, E57,
numpy), with the units, axes and matrix they were read with. Imports only core.base."""
