#version 450
// Visibility pass: the host's cull hands every kept triangle's corners over already in clip
// space (triangle_cull.h DeviceVertex: snapped and divided where the host can, so that lavapipe's
// own snapping lands where the host's small-triangle raster does), three per triangle, in the
// order of the view's kept list. Nothing but the position leaves the vertex stage (no varyings to
// set up per triangle); everything else is rebuilt per pixel from the triangle id.
layout(location = 0) in vec4 position;
void main() { gl_Position = position; }
