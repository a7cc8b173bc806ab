#version 450
// Drawn primitive + 1 (0 = background). Each view draws its kept triangles' corners from the
// start of the bound vertex range, so gl_PrimitiveID indexes the view's kept list; the host maps
// it to the mesh triangle.
layout(location = 0) out uint id;
void main() { id = uint(gl_PrimitiveID) + 1u; }
