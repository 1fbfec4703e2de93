// Baseline for shader-stats: classic vertex animation texture with frame interpolation. One texel
// column per vertex, one row per frame, in a position texture and a normal texture; the vertex
// blends its two neighbouring frames.
layout(set = 0, binding = 1) uniform texture2D vat_positions;
layout(set = 0, binding = 2) uniform texture2D vat_normals;
layout(set = 0, binding = 0) uniform Play { vec4 play; };  // time, rate, frames, first row
layout(location = 0) out vec3 v_normal;

void main() {
    float f = mod(play.x * play.y, play.z);
    int a = int(floor(f));
    int b = (a + 1) % int(play.z);
    float u = f - float(a);
    int row = int(play.w);
    ivec2 ia = ivec2(gl_VertexIndex, row + a), ib = ivec2(gl_VertexIndex, row + b);
    vec3 p = mix(texelFetch(vat_positions, ia, 0).xyz, texelFetch(vat_positions, ib, 0).xyz, u);
    v_normal = normalize(mix(texelFetch(vat_normals, ia, 0).xyz, texelFetch(vat_normals, ib, 0).xyz, u));
    gl_Position = vec4(p, 1.0);
}
