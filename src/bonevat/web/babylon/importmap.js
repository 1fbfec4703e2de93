// The import map of bonevat's Babylon build (tools/vendor_babylon.py): sends every Babylon module
// bonevat's pages import to babylon.module.js. <script src="/babylon/importmap.js"
// data-imports='{"bonevat-babylon": "..."}'></script> before the page's module scripts.
(() => {
  const me = document.currentScript;
  const imports = { ...{
 "@babylonjs/core/Animations/animatable.js": "/babylon/babylon.module.js",
 "@babylonjs/core/BakedVertexAnimation/bakedVertexAnimationManager.js": "/babylon/babylon.module.js",
 "@babylonjs/core/BakedVertexAnimation/vertexAnimationBaker.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Buffers/buffer.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Cameras/arcRotateCamera.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Cameras/camera.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Cameras/universalCamera.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Culling/boundingInfo.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Culling/ray.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Engines/constants.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Engines/engine.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Instrumentation/sceneInstrumentation.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Lights/hemisphericLight.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Loading/sceneLoader.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Materials/Textures/Loaders/EXR/exrLoader.configuration.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Materials/Textures/renderTargetTexture.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Materials/Textures/texture.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Materials/material.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Materials/materialPluginBase.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Materials/shadowDepthWrapper.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Materials/standardMaterial.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Maths/math.color.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Maths/math.vector.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Meshes/mesh.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Meshes/thinInstanceMesh.js": "/babylon/babylon.module.js",
 "@babylonjs/core/Meshes/transformNode.js": "/babylon/babylon.module.js",
 "@babylonjs/core/scene.js": "/babylon/babylon.module.js",
 "@babylonjs/loaders/glTF/2.0/glTFLoader.js": "/babylon/babylon.module.js"
},
    ...JSON.parse(me.dataset.imports ?? "{}") };
  const map = document.createElement("script");
  map.type = "importmap";
  map.textContent = JSON.stringify({ imports });
  me.after(map);
})();
