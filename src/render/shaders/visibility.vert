#version 450
// Visibility pass: only the position leaves the vertex stage (no varyings to set up per
// triangle); everything else is rebuilt per pixel from the triangle id. The skinned positions
// come in as a vertex attribute (lavapipe's fast vertex-fetch path, not a storage-buffer gather).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(location = 0) in vec4 position;  // framed world, from skin.vert
layout(std430, set = 0, binding = 3) readonly buffer Views { ViewData views[]; };

layout(push_constant) uniform Push { uint view; } pc;

void main() { gl_Position = views[pc.view].clip_from_world * position; }
