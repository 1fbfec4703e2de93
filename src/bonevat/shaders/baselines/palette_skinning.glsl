// Baseline for shader-stats: matrix-palette skinning as web engines do it for skinned meshes.
// The CPU uploads each bone's 4x4 skin matrix (pose x inverse bind) every frame into a texture,
// 4 texels per bone; the vertex blends 4 matrices by its JOINTS_0 / WEIGHTS_0. No frame
// interpolation (the pose is already the current one).
layout(set = 0, binding = 1) uniform texture2D bone_matrices;
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in uvec4 joints;
layout(location = 3) in vec4 weights;
layout(location = 0) out vec3 v_normal;

mat4 bone_matrix(uint j) {
    int x = int(j) * 4;
    return mat4(texelFetch(bone_matrices, ivec2(x, 0), 0), texelFetch(bone_matrices, ivec2(x + 1, 0), 0),
                texelFetch(bone_matrices, ivec2(x + 2, 0), 0), texelFetch(bone_matrices, ivec2(x + 3, 0), 0));
}

void main() {
    mat4 skin = weights.x * bone_matrix(joints.x) + weights.y * bone_matrix(joints.y)
              + weights.z * bone_matrix(joints.z) + weights.w * bone_matrix(joints.w);
    v_normal = normalize(mat3(skin) * normal);
    gl_Position = skin * vec4(position, 1.0);
}
