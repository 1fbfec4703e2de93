// Positions skinned by Babylon's own VAT, read back: ?glb=URL&clips=[{name,index,rate,frames}]
// &cases=[[clip, time], ...]&half=0|1 → { rows, bytes, width, height, positions: [[base64 per mesh]] }.
import { base64, bakeBabylonVat, createScene, loadCharacter, vatReader } from "./babylon_vat.js";

const query = new URLSearchParams(location.search);

async function main() {
  const { scene, camera } = createScene(document.getElementById("c"));
  const character = await loadCharacter(scene, query.get("glb"));
  const clips = JSON.parse(query.get("clips"));
  const cases = JSON.parse(query.get("cases"));
  const vat = bakeBabylonVat(scene, character, clips, { half: query.get("half") === "1" });
  const reader = await vatReader(scene, camera, character, vat);
  const positions = [];
  for (const [clip, time] of cases) {
    const meshes = await reader.read(vat.rows[clip], time);
    positions.push(meshes.map(base64));
  }
  return {
    rows: vat.rows,
    bytes: vat.bytes,
    width: vat.width,
    height: vat.height,
    bones: character.skeleton.bones.length,
    meshes: character.meshes.map((m) => ({ name: m.name, vertices: m.getTotalVertices() })),
    positions,
  };
}

window.__bonevat = main().catch((e) => ({ error: String(e.stack ?? e) }));
