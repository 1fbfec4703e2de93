// bonevat @VERSION@: three.js (WebGL2) integration for bake "@NAME@", mode @MODE@.
//
//   import { applyBonevat } from "./bonevat_three.js";
//   const tex = await new EXRLoader().setDataType(THREE.HalfFloatType).loadAsync("@NAME@.exr");
//   tex.magFilter = tex.minFilter = THREE.NearestFilter; tex.generateMipmaps = false;
//   const material = new THREE.MeshStandardMaterial({ ... });
//   const uniforms = applyBonevat(material, tex);    // then each frame: uniforms.bv_time.value = t
//
// Per instance, an InstancedBufferAttribute "bv_playback" (vec4: clip, start, speed, loop 0/1)
// chooses the clip and its timing; the GPU computes each instance's frame from bv_time. The
// encoded GLB's COLOR_0 and TEXCOORD_1 (three.js: "color", "uv1") carry the skin: load it with
// vertex colours kept linear. TEXCOORD_2 ("uv2") is used only by skeletons over 128 bones.

export const bonevatParsVertex = /* glsl */ `
uniform highp sampler2D bv_bones;
uniform float bv_time;
attribute vec4 bv_playback;
attribute vec2 uv1;
#ifdef BV_WIDE_INDICES
attribute vec2 uv2;
#endif
vec3 bv_position;
vec3 bv_tangent;
@GLSL@
`;

// Replaces three.js's skinnormal_vertex: skin once, keep the position for skinning_vertex.
export const bonevatSkinNormalVertex = /* glsl */ `
#ifdef BV_WIDE_INDICES
vec2 bv_uv2 = uv2;
#else
vec2 bv_uv2 = vec2(0.0);
#endif
#ifdef USE_TANGENT
vec3 bv_tangent_in = objectTangent;
#else
vec3 bv_tangent_in = vec3(1.0, 0.0, 0.0);
#endif
bv_skin(position, objectNormal, bv_tangent_in, vec4(color.rgb, color.a), uv1, bv_uv2,
        int(bv_playback.x), bv_clip_time(bv_time, bv_playback.y, bv_playback.z), bv_playback.w > 0.5,
        bv_position, objectNormal, bv_tangent);
#ifdef USE_TANGENT
objectTangent = bv_tangent;
#endif
`;

// Replaces three.js's skinning_vertex.
export const bonevatSkinningVertex = /* glsl */ `
transformed = bv_position;
`;

export function applyBonevat(material, boneTexture) {
  const uniforms = { bv_bones: { value: boneTexture }, bv_time: { value: 0 } };
  material.vertexColors = true;
  material.onBeforeCompile = (shader) => {
    Object.assign(shader.uniforms, uniforms);
    shader.vertexShader = shader.vertexShader
      .replace("#include <common>", "#include <common>\n" + bonevatParsVertex)
      .replace("#include <skinnormal_vertex>", bonevatSkinNormalVertex)
      .replace("#include <skinning_vertex>", bonevatSkinningVertex);
  };
  return uniforms;
}
