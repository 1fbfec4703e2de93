// A stadium bowl for a bake's character: `count` seats in elliptical rows around a pitch, each row
// a step higher and further out, everyone facing the pitch; clips, phases, speeds and tints drawn
// from a seeded generator, so a layout is the same on every run (the viewer, the benchmark).
import * as THREE from "three";

export function mulberry32(seed) {
  return () => {
    seed |= 0;
    seed = (seed + 0x6d2b79f5) | 0;
    let t = Math.imul(seed ^ (seed >>> 15), 1 | seed);
    t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

/** The character's standing height and the bowl's measures, from every clip's bounds. */
export function bowlMeasures(meta) {
  const box = new THREE.Box3();
  for (const item of meta.meshes.items) for (const b of item.bounds ?? []) box.expandByPoint(new THREE.Vector3(...b.min)).expandByPoint(new THREE.Vector3(...b.max));
  const h = box.isEmpty() ? (meta.accuracy?.diagonal ?? 1) : box.max.y - box.min.y;
  return { height: h, seat: 0.6 * h, row: 0.9 * h, rise: 0.35 * h, a: 110 * h, b: 75 * h };
}

/**
 * Seats: [{ position: Vector3, angle (about y, facing the pitch), row }], inner rows first.
 * The pitch is the ellipse x²/a² + z²/b² = 1; row r's ellipse is r·row further out, r·rise higher.
 */
export function seats(meta, count) {
  const m = bowlMeasures(meta);
  const out = [];
  for (let r = 0; out.length < count; r++) {
    const a = m.a + r * m.row;
    const b = m.b + r * m.row;
    const perimeter = Math.PI * (3 * (a + b) - Math.sqrt((3 * a + b) * (a + 3 * b))); // Ramanujan
    const n = Math.floor(perimeter / m.seat);
    for (let k = 0; k < n && out.length < count; k++) {
      const phi = ((k + 0.5 * (r % 2)) / n) * 2 * Math.PI;
      const position = new THREE.Vector3(a * Math.cos(phi), r * m.rise, b * Math.sin(phi));
      out.push({ position, angle: Math.atan2(-position.x, -position.z), row: r });
    }
  }
  return { seats: out, rows: out.length ? out[out.length - 1].row + 1 : 0, ...m };
}

/** Playback and tint per seat: mostly idling, some cheering on the move; home and away colours. */
export function spectators(bake, count, seed = 7) {
  const rand = mulberry32(seed);
  const names = bake.clips.map((c) => c.name);
  const pick = (want) => names.findIndex((n) => n.toLowerCase().includes(want));
  const idle = Math.max(0, pick("idle"));
  const others = bake.clips.map((c, i) => i).filter((i) => i !== idle && (bake.clips[i].period || bake.clips[i].duration) > 0);
  const home = new THREE.Color(0xc8102e);
  const away = new THREE.Color(0x1d4ed8);
  const out = [];
  const color = new THREE.Color();
  for (let i = 0; i < count; i++) {
    const clip = others.length && rand() < 0.3 ? others[Math.floor(rand() * others.length)] : idle;
    const period = bake.clips[clip].period || bake.clips[clip].duration || 1;
    const tint = color.copy(rand() < 0.55 ? home : away).lerp(new THREE.Color(1, 1, 1), 0.35 * rand()).clone();
    out.push({ clip, start: -rand() * period, speed: 0.8 + 0.4 * rand(), tint });
  }
  return out;
}

/** Place a crowd (LodCrowd or BonevatCrowd) in the bowl: matrices, playback, tints where it takes them. */
export function seatCrowd(crowd, bake, count, seed = 7) {
  const bowl = seats(bake.meta, count);
  const who = spectators(bake, count, seed);
  const m = new THREE.Matrix4();
  const q = new THREE.Quaternion();
  const up = new THREE.Vector3(0, 1, 0);
  const one = new THREE.Vector3(1, 1, 1);
  for (let i = 0; i < count; i++) {
    const s = bowl.seats[i];
    crowd.setMatrixAt(i, m.compose(s.position, q.setFromAxisAngle(up, s.angle), one));
    crowd.setPlayback(i, { clip: who[i].clip, start: who[i].start, speed: who[i].speed });
    if (crowd.setColorAt) crowd.setColorAt(i, who[i].tint);
  }
  return bowl;
}

/** The bowl's ground: the pitch and the stands' slope under the seats. */
export function bowlScenery(bowl) {
  const group = new THREE.Group();
  const pitch = new THREE.Mesh(new THREE.CircleGeometry(1, 96), new THREE.MeshStandardMaterial({ color: 0x3f7d3a, roughness: 1 }));
  pitch.rotation.x = -Math.PI / 2;
  pitch.scale.set(bowl.a - bowl.row, bowl.b - bowl.row, 1);
  group.add(pitch);
  // the stands: a band from the pitch's edge row up to the last row, the rows' ellipses at its rims
  const depth = bowl.rows * bowl.row;
  const top = bowl.rows * bowl.rise;
  const low = -0.5 * bowl.rise;
  const seg = 192;
  const vertices = [];
  const index = [];
  for (let k = 0; k <= seg; k++) {
    const phi = (k / seg) * 2 * Math.PI;
    const [c, s] = [Math.cos(phi), Math.sin(phi)];
    const lift = -0.02 * bowl.height;
    vertices.push((bowl.a - 0.5 * bowl.row) * c, low + lift, (bowl.b - 0.5 * bowl.row) * s);
    vertices.push((bowl.a + depth - 0.5 * bowl.row) * c, top + low + lift, (bowl.b + depth - 0.5 * bowl.row) * s);
    if (k < seg) index.push(2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 1, 2 * k + 3, 2 * k + 2);
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(vertices, 3));
  geometry.setIndex(index);
  geometry.computeVertexNormals();
  const stands = new THREE.Mesh(geometry, new THREE.MeshStandardMaterial({ color: 0x55585e, roughness: 0.9, side: THREE.DoubleSide }));
  group.add(stands);
  return group;
}

/** The hand a spectator holds a prop in: a right hand among the metadata's sockets.bones, else a left one, else null. */
export function handBone(meta) {
  const bones = meta.sockets?.bones ?? [];
  const hand = (side) => bones.find((b) => new RegExp(`(${side}.?hand|hand.?${side[0]}\\b|hand.?${side})$`, "i").test(b));
  return hand("right") ?? hand("left") ?? bones.find((b) => /hand$/i.test(b)) ?? null;
}

/**
 * A flag on a stick, `h` tall (the character's height): the stick along +y from the hand, the cloth at
 * its top. One geometry, one material: one prop type, drawn once per LOD bucket by LodCrowd.attach.
 */
export function flagMesh(h, color = 0xf5c400) {
  const stick = new THREE.CylinderGeometry(0.012 * h, 0.012 * h, 0.9 * h, 6).translate(0, 0.35 * h, 0);
  const cloth = new THREE.BoxGeometry(0.004 * h, 0.2 * h, 0.3 * h).translate(0, 0.7 * h, 0.15 * h);
  const parts = [stick, cloth].map((g) => g.toNonIndexed());
  const geometry = new THREE.BufferGeometry();
  for (const name of ["position", "normal"]) {
    const arrays = parts.map((g) => g.attributes[name].array);
    const all = new Float32Array(arrays.reduce((n, a) => n + a.length, 0));
    arrays.reduce((o, a) => (all.set(a, o), o + a.length), 0);
    geometry.setAttribute(name, new THREE.BufferAttribute(all, 3));
  }
  const mesh = new THREE.Mesh(geometry, new THREE.MeshStandardMaterial({ color, roughness: 0.7, side: THREE.DoubleSide }));
  mesh.name = "flag";
  return mesh;
}

/**
 * Bone space → the flag's: the inverse of the hand's rotation and scale at the start of the crowd's
 * first idle clip (bake.boneMatrixAt), so a spectator at rest holds the flag upright in scene units
 * (a bind matrix may scale, e.g. an armature at 1/100); the flag then turns with the hand.
 */
export function propOffset(bake, bone) {
  const idle = Math.max(0, bake.clips.findIndex((c) => c.name.toLowerCase().includes("idle")));
  const g = bake.boneMatrixAt({ clip: idle }, bone, 0);
  const s = 1 / new THREE.Vector3().setFromMatrixColumn(g, 0).length(); // G's linear part is s⁻¹ R
  return new THREE.Matrix4().extractRotation(g).transpose().multiply(new THREE.Matrix4().makeScale(s, s, s)); // s Rᵀ
}

/** Every instance that holds a prop: a `fraction` of them, drawn by a seeded generator. */
export function propHolders(count, fraction, seed = 11) {
  const rand = mulberry32(seed);
  const out = [];
  for (let i = 0; i < count; i++) if (rand() < fraction) out.push(i);
  return out;
}
