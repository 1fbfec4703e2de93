// bonevat-three LOD crowds: many instances drawn by mesh LOD × influence count, culled and
// switched per spatial cell, all against the bake's one bone texture.
//
//   import { loadBake } from "bonevat-three";
//   import { loadLods, LodCrowd } from "bonevat-three/lod";
//   const bake = await loadBake("bakes/soldier/");
//   const crowd = new LodCrowd(bake, await loadLods(bake), 100000);
//   crowd.setMatrixAt(i, matrix); crowd.setPlayback(i, { clip: "Run" }); crowd.setColorAt(i, color);
//   scene.add(crowd);
//   // each frame, before renderer.render():
//   crowd.update(camera, renderer.getDrawingBufferSize(v).y);
//
// Design. Instances are sorted once by the grid cell they stand in, so a cell is a contiguous
// range of slots in one float texture holding every instance's affine rows, playback and tint.
// Each bucket (one row of `mesh_lods.switch`: a mesh level and an influence count) is one draw
// per primitive: the level's geometry instanced over a per-instance attribute holding the slots
// it draws. Per frame the crowd visits cells only: a cell is culled by its box against the
// frustum and given the cheapest bucket whose switch distance its nearest point is beyond. A
// bucket's slot list (a SlotList: in no particular order, allocated at the crowd's size once)
// changes only where a cell leaves or joins it: a cell joining appends its slots, a cell leaving
// fills its entries from the list's tail, and only those entries are uploaded (bufferSubData of
// the changed ranges, never a reallocation). The per-frame CPU work grows with the cell count and
// the cells that change, not with the instances; the draw count is buckets × primitives whatever
// the crowd's size. crowd.compile() also uploads every buffer and the instance texture and binds
// every draw's attributes once (a draw of no instances), so no frame of a walk through the crowd
// pays a first upload.
//
// Props (crowd.attach(propMesh, bone, offset, { instances })) follow a bone of the instances that
// hold them: per bucket one more draw per prop, its slot list the holders among the bucket's cells
// (each cell's holders a contiguous run of the prop's sorted slots), changed with the bucket's.

import {
  Box3,
  DataTexture,
  FloatType,
  Frustum,
  Group,
  InstancedBufferAttribute,
  InstancedBufferGeometry,
  Matrix4,
  Mesh,
  MeshBasicMaterial,
  NearestFilter,
  NoBlending,
  OrthographicCamera,
  Points,
  RGBAFormat,
  Scene,
  Sphere,
  Vector3,
  WebGLRenderTarget,
} from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { boneIndex, boneMatrixAt, patchSocketMaterial } from "./bonevat-sockets.js";

// Instance texels: affine rows 0..2, playback (clip, start, speed, loop), tint (r, g, b, unused).
const TEXELS = 5;
const PER_ROW = 256;

/**
 * The slots one draw instances, as an InstancedBufferAttribute of fixed capacity whose first
 * `length` entries are drawn. Entries are ids' values (an id: an instance's slot, or a prop holder's
 * index); `pos` (shared by every list over the same ids: an id is in one list at a time) is each
 * id's entry, -1 in none. add() appends a run of ids, remove() fills their entries from the tail;
 * flush() hands three.js the changed entries as update ranges.
 */
class SlotList {
  constructor(capacity, pos, values) {
    this.attribute = new InstancedBufferAttribute(new Float32Array(Math.max(1, capacity)), 1);
    this.attribute.setUsage(35048); // DYNAMIC_DRAW
    this.ids = new Int32Array(Math.max(1, capacity));
    this.pos = pos;
    this.values = values; // id → the slot drawn (null: the id is the slot)
    this.length = 0;
    this.changed = []; // entries written since the last flush (appends as [start, count] pairs)
    this.uploaded = 0;
  }

  /** Append ids first .. first + n - 1. */
  add(first, n) {
    const { ids, pos, values } = this;
    const array = this.attribute.array;
    const start = this.length;
    for (let k = 0; k < n; k++) {
      const id = first + k;
      ids[start + k] = id;
      array[start + k] = values ? values[id] : id;
      pos[id] = start + k;
    }
    this.length += n;
    if (n) this.changed.push(start, n);
  }

  /** Remove ids first .. first + n - 1: each entry takes the tail's. */
  remove(first, n) {
    const { ids, pos } = this;
    const array = this.attribute.array;
    for (let id = first; id < first + n; id++) {
      const p = pos[id];
      const last = --this.length;
      if (p !== last) {
        const moved = ids[last];
        ids[p] = moved;
        array[p] = array[last];
        pos[moved] = p;
        this.changed.push(p, 1);
      }
      pos[id] = -1;
    }
  }

  clear() {
    for (let k = 0; k < this.length; k++) this.pos[this.ids[k]] = -1;
    this.length = 0;
    this.changed.length = 0;
  }

  /** The entries written since the last flush, within the list, as three.js update ranges. Returns how many. */
  flush() {
    const c = this.changed;
    const a = this.attribute;
    let n = 0;
    let start = -1;
    let end = -1;
    // pairs in the order written: merge those that touch, clip to the list's length
    for (let k = 0; k < c.length; k += 2) {
      const s = c[k];
      const e = Math.min(s + c[k + 1], this.length);
      if (e <= s) continue;
      if (s >= start && s <= end) end = Math.max(end, e);
      else {
        if (end > start) {
          a.addUpdateRange(start, end - start);
          n += end - start;
        }
        start = s;
        end = e;
      }
    }
    if (end > start) {
      a.addUpdateRange(start, end - start);
      n += end - start;
    }
    c.length = 0;
    if (n) a.needsUpdate = true;
    this.uploaded += n;
    return n;
  }
}

function joinUrl(base, file) {
  return base.endsWith("/") ? base + file : base + "/" + file;
}

/**
 * The switch table of a bake's metadata as [{ level, influences, distance, error }], with the figures
 * it was computed for; a bake without `mesh_lods.switch` has one row, LOD 0 with 4 influences.
 */
export function switchTable(meta) {
  const sw = meta.mesh_lods?.switch;
  if (!sw?.rows?.length) return { resolution: 1080, fov_degrees: 60, pixels: 1, rows: [{ level: 0, influences: 4, distance: 0, error: 0 }] };
  const rows = sw.rows.map((r) => ({ level: r.level, influences: r.influences, distance: r.distance, error: r.error }));
  if (!rows.some((r) => r.level === 0 && r.influences === 4)) rows.unshift({ level: 0, influences: 4, distance: 0, error: 0 });
  return { resolution: sw.resolution, fov_degrees: sw.fov_degrees, pixels: sw.pixels, rows };
}

/**
 * The bake's mesh levels: [{ level, file, parts: [{ name, item, geometry, material }] }], level 0
 * the bake's own GLB, then every `mesh_lods.levels` file (the contract: the same nodes, items and
 * materials, fewer vertices). Materials are the files' own, unpatched.
 */
export async function loadLods(bake, { manager } = {}) {
  const files = [{ level: 0, file: bake.meta.meshes.file }, ...(bake.meta.mesh_lods?.levels ?? [])];
  const loader = new GLTFLoader(manager);
  const levels = await Promise.all(
    files.map(async ({ level, file }) => {
      const gltf = await loader.loadAsync(joinUrl(bake.url, file));
      const parts = [];
      const items = bake.meta.meshes.items;
      let k = 0;
      for (const node of gltf.parser.json.nodes ?? []) {
        if (node.mesh === undefined) continue;
        const object = await gltf.parser.getDependency("mesh", node.mesh);
        const prims = object.isMesh ? [object] : object.children.filter((c) => c.isMesh);
        const item = items[k++];
        for (const prim of prims) parts.push({ name: item?.name ?? node.name, item, geometry: prim.geometry, material: prim.material });
      }
      const lod0 = bake.parts.length;
      if (parts.length !== lod0) throw new Error(`bonevat: ${file} has ${parts.length} primitives, the bake ${lod0}`);
      return { level, file, parts, vertices: parts.reduce((n, p) => n + p.geometry.attributes.position.count, 0) };
    }),
  );
  return levels.sort((a, b) => a.level - b.level);
}

/** GLSL: the crowd's instance texture and an instance's texel k, by slot (the bv_instance attribute). */
const INSTANCE_PARS = [
  "uniform highp sampler2D bv_instances;",
  "attribute float bv_instance;",
  `vec4 bv_instance_texel(int slot, int k) { return texelFetch(bv_instances, ivec2((slot % ${PER_ROW}) * ${TEXELS} + k, slot / ${PER_ROW}), 0); }`,
].join("\n");

/** Socket hooks (bonevat-sockets.js's patchSocketMaterial) that read a prop holder's playback and affine rows from the instance texture. */
function propHooks(instances) {
  return {
    key: "lodcrowd",
    pars: INSTANCE_PARS,
    main: [
      "int bv_slot = int(bv_instance + 0.5);",
      "vec4 bv_socket_playback = bv_instance_texel(bv_slot, 3);",
      "mat4 bv_socket_place = transpose(mat4(bv_instance_texel(bv_slot, 0), bv_instance_texel(bv_slot, 1), bv_instance_texel(bv_slot, 2), vec4(0.0, 0.0, 0.0, 1.0)));",
    ].join("\n"),
    uniforms: { bv_instances: instances },
  };
}

/** The GLSL names this module gives the bake's attributes (bonevat-three's ATTRIBUTES). */
const RENAME = { color: "bv_color", uv1: "bv_uv1", uv2: "bv_uv2" };

/**
 * A view of the bake that skins with `influences` and reads each instance's affine rows, playback
 * and tint from the crowd's texture, slot from the `bv_instance` attribute: bake.patchMaterial
 * through it makes a material for one bucket.
 */
function bucketBake(bake, influences, instances) {
  const view = Object.create(bake);
  view.cacheKey = `${bake.cacheKey}:lodcrowd:${influences}`;
  view.uniforms = { ...bake.uniforms, bv_instances: instances };
  view.parsVertex = () =>
    [
      `#define BV_INFLUENCES ${influences}`,
      bake.parsVertex(false), // bv_skin alone: a LOD crowd's instances do not fade
      INSTANCE_PARS,
      "varying vec3 bv_tint;",
      "",
    ].join("\n");
  view.skinVertex = () =>
    [
      "int bv_slot = int(bv_instance + 0.5);",
      "vec4 bv_row0 = bv_instance_texel(bv_slot, 0);",
      "vec4 bv_row1 = bv_instance_texel(bv_slot, 1);",
      "vec4 bv_row2 = bv_instance_texel(bv_slot, 2);",
      "vec4 bv_inst_playback = bv_instance_texel(bv_slot, 3);",
      "bv_tint = bv_instance_texel(bv_slot, 4).rgb;",
      bake.skinVertex(false).replaceAll("bv_playback", "bv_inst_playback"),
      "{",
      "  mat3 bv_linear = transpose(mat3(bv_row0.xyz, bv_row1.xyz, bv_row2.xyz));",
      "  bv_position = bv_linear * bv_position + vec3(bv_row0.w, bv_row1.w, bv_row2.w);",
      "  bv_normal = bv_linear * bv_normal;", // rotation and uniform scale: the normal's direction is kept
      "  bv_tangent = bv_linear * bv_tangent;",
      "}",
    ].join("\n");
  return view;
}

/** Patch `material` for a bucket: skinning as `view` says, the instance tint on the diffuse colour. */
function bucketMaterial(view, material) {
  view.patchMaterial(material);
  const skin = material.onBeforeCompile;
  material.onBeforeCompile = (shader, renderer) => {
    skin.call(material, shader, renderer);
    if (shader.fragmentShader.includes("#include <color_fragment>")) {
      shader.fragmentShader = shader.fragmentShader
        .replace("#include <common>", "#include <common>\nvarying vec3 bv_tint;")
        .replace("#include <color_fragment>", "#include <color_fragment>\ndiffuseColor.rgb *= bv_tint;");
    }
  };
  return material;
}

/**
 * A crowd of `count` instances drawn by cells and LOD buckets (see the design note above).
 *
 * options: cellSize (scene units; default: about `cells` cells over the crowd's ground extent),
 * cells (default 1000), pixels (the screen-error budget, default the switch table's), material
 * (a function (part, level, influences) → material to patch; default the GLB's own, cloned).
 */
export class LodCrowd extends Group {
  constructor(bake, levels, count, { cellSize, cells = 1000, pixels, material } = {}) {
    super();
    this.bake = bake;
    this.levels = levels;
    this.count = count;
    this.name = `bonevat-lod:${bake.meta.name}`;
    this.table = switchTable(bake.meta);
    this.pixels = pixels ?? this.table.pixels ?? 1;
    this.cellSize = cellSize;
    this.targetCells = cells;
    // per instance, as set (input order): translation+linear rows, playback, tint
    this.input = new Float32Array(count * TEXELS * 4);
    const identity = new Matrix4();
    for (let i = 0; i < count; i++) {
      this.#writeMatrix(this.input, i, identity);
      this.input.set([0, 0, 1, 1, 1, 1, 1, 1], i * TEXELS * 4 + 12);
    }
    const rows = Math.max(1, Math.ceil(count / PER_ROW));
    this.texture = new DataTexture(new Float32Array(PER_ROW * TEXELS * rows * 4), PER_ROW * TEXELS, rows, RGBAFormat, FloatType);
    this.texture.minFilter = this.texture.magFilter = NearestFilter;
    this.texture.generateMipmaps = false;
    this.instancesUniform = { value: this.texture };
    // the bounding sphere of every clip's bounds, in the mesh's space (bonevat.json items[].bounds)
    const box = new Box3();
    for (const item of bake.meta.meshes.items) for (const b of item.bounds ?? []) box.expandByPoint(new Vector3(...b.min)).expandByPoint(new Vector3(...b.max));
    if (box.isEmpty()) for (const p of bake.parts) box.union(p.geometry.boundingBox ?? new Box3().setFromBufferAttribute(p.geometry.attributes.position));
    this.sphere = box.getBoundingSphere(new Sphere());
    this.slotPos = new Int32Array(Math.max(1, count)).fill(-1); // each slot's entry in its bucket's list
    // buckets: one per switch row whose level is loaded
    const byLevel = new Map(levels.map((l) => [l.level, l]));
    this.buckets = this.table.rows
      .filter((r) => byLevel.has(r.level))
      .map((row) => {
        const level = byLevel.get(row.level);
        const list = new SlotList(count, this.slotPos, null);
        const slots = list.attribute;
        const view = bucketBake(bake, row.influences, this.instancesUniform);
        const meshes = level.parts.map((part) => {
          const geometry = new InstancedBufferGeometry();
          for (const [name, attribute] of Object.entries(part.geometry.attributes)) geometry.setAttribute(RENAME[name] ?? name, attribute);
          geometry.setIndex(part.geometry.index);
          geometry.setAttribute("bv_instance", slots);
          geometry.instanceCount = 0;
          const chosen = material ? material(part, row.level, row.influences) : part.material.clone();
          const mesh = new Mesh(geometry, bucketMaterial(view, chosen));
          mesh.name = `${part.name}:LOD${row.level}:${row.influences}`;
          mesh.frustumCulled = false; // the crowd culls by cell
          mesh.visible = false;
          this.add(mesh);
          return mesh;
        });
        return { ...row, cost: level.vertices * (1 + row.influences), vertices: level.vertices, list, slots, meshes, count: 0, view };
      });
    // the choice as a step function of distance: past thresholds[j] (a row's switch distance, in
    // the table's units) the cheapest eligible bucket is best[j] (ties: the first row)
    this.thresholds = [...new Set(this.buckets.map((b) => b.distance))].sort((x, y) => x - y);
    this.best = this.thresholds.map((t) => {
      let choice = -1;
      this.buckets.forEach((b, k) => {
        if (b.distance <= t && (choice < 0 || b.cost < this.buckets[choice].cost)) choice = k;
      });
      return choice;
    });
    this.order = null; // instance → slot, once built
    this.cellList = [];
    this.props = [];
    this.dirty = true;
    this.refill = false;
    this._changed = new Set();
    this._frustum = new Frustum();
    this._m = new Matrix4();
    this._v = new Vector3();
  }

  #writeMatrix(array, i, m) {
    const e = m.elements;
    const o = i * TEXELS * 4;
    for (let r = 0; r < 3; r++) array.set([e[r], e[4 + r], e[8 + r], e[12 + r]], o + 4 * r);
  }

  #slotOffset(i) {
    return (this.order ? this.order[i] : i) * TEXELS * 4;
  }

  /** Instance i's transform (rotation, uniform scale, translation). Moving instances after the first update re-sorts the cells. */
  setMatrixAt(i, matrix) {
    this.#writeMatrix(this.input, i, matrix);
    this.dirty = true;
  }

  /** Instance i plays `clip` (name or index) from scene time `start`, at `speed`, looping or clamped. */
  setPlayback(i, { clip = 0, start = 0, speed = 1, loop = true } = {}) {
    const v = [this.bake.clipIndex(clip), start, speed, loop ? 1 : 0];
    this.input.set(v, i * TEXELS * 4 + 12);
    if (this.order) {
      this.texture.image.data.set(v, this.#slotOffset(i) + 12);
      this.texture.needsUpdate = true;
    }
  }

  /** Instance i's playback as set: { clip, start, speed, loop }. */
  getPlayback(i) {
    const [clip, start, speed, loop] = this.input.subarray(i * TEXELS * 4 + 12, i * TEXELS * 4 + 16);
    return { clip, start, speed, loop: loop > 0.5 };
  }

  /** Instance i's transform as set (a Matrix4). */
  getMatrixAt(i, matrix = new Matrix4()) {
    const r = this.input.subarray(i * TEXELS * 4, i * TEXELS * 4 + 12);
    return matrix.set(...r, 0, 0, 0, 1);
  }

  /** Instance i's `bone` at scene time `time` (default the bake's clock), in the crowd's space, times `offset`. */
  boneMatrixAt(i, bone, time = this.bake.time, offset = null, target = undefined) {
    return boneMatrixAt(this, i, bone, time, offset, target);
  }

  /**
   * Put `propMesh` (its geometry and material) in the `bone` (name or index, bonevat.json's
   * sockets.bones) of the instances listed in `instances` (default every instance), placed by
   * `offset` (a Matrix4 in the bone's space), following each holder's playback on the GPU (the
   * bake's bv_bone_transform). Drawn with the crowd: one draw per bucket holding a visible holder.
   * Returns the prop: { name, bone, instances, material, meshes (one per bucket), patch(material) }
   * (`patch` makes another material draw this prop's path, for a read-back).
   */
  attach(propMesh, bone, offset = new Matrix4(), { instances } = {}) {
    const index = boneIndex(this.bake, bone);
    const holders = Int32Array.from(instances ?? { length: this.count }, (x, k) => (instances ? x : k));
    for (const i of holders) if (!(i >= 0 && i < this.count)) throw new Error(`bonevat: attach: no instance ${i} in a crowd of ${this.count}`);
    const uniforms = { bv_socket_bone: { value: index }, bv_socket_offset: { value: offset.clone() } };
    const hooks = propHooks(this.instancesUniform);
    const patch = (material) => {
      material.userData.bvSocket = uniforms;
      return patchSocketMaterial(this.bake, material, hooks);
    };
    const material = patch(propMesh.material.clone());
    const name = `${propMesh.name || "prop"}@${this.bake.meta.bones[index].name}`;
    const prop = { name, bone: index, instances: holders, uniforms, material, patch, slots: null, cells: null, drawn: this.buckets.map(() => 0) };
    prop.pos = new Int32Array(Math.max(1, holders.length)).fill(-1);
    prop.lists = this.buckets.map(() => new SlotList(holders.length, prop.pos, null));
    prop.meshes = this.buckets.map((b, k) => {
      const geometry = new InstancedBufferGeometry();
      for (const [key, attribute] of Object.entries(propMesh.geometry.attributes)) geometry.setAttribute(key, attribute);
      geometry.setIndex(propMesh.geometry.index);
      geometry.setAttribute("bv_instance", prop.lists[k].attribute);
      geometry.instanceCount = 0;
      const mesh = new Mesh(geometry, material);
      mesh.name = `${name}:LOD${b.level}:${b.influences}`;
      mesh.frustumCulled = false;
      mesh.visible = false;
      this.add(mesh);
      return mesh;
    });
    this.props.push(prop);
    if (this.order) {
      this.#propCells(prop);
      this.refill = true; // the new prop's lists from every drawn cell on the next update
    }
    return prop;
  }

  // A prop's holders as sorted slots, and per cell the run of them that stands in it.
  #propCells(prop) {
    const slots = Float32Array.from(prop.instances, (i) => this.order[i]).sort();
    prop.slots = slots;
    for (const list of prop.lists) {
      list.clear();
      list.values = slots;
    }
    prop.cells = new Int32Array(2 * this.cellList.length);
    let j = 0;
    this.cellList.forEach((cell, c) => {
      while (j < slots.length && slots[j] < cell.start) j++;
      const first = j;
      while (j < slots.length && slots[j] < cell.start + cell.count) j++;
      prop.cells[2 * c] = first;
      prop.cells[2 * c + 1] = j - first;
    });
  }

  /** Instance i's tint (a THREE.Color), multiplied into the material's diffuse colour. */
  setColorAt(i, color) {
    const v = [color.r, color.g, color.b, 1];
    this.input.set(v, i * TEXELS * 4 + 16);
    if (this.order) {
      this.texture.image.data.set(v, this.#slotOffset(i) + 16);
      this.texture.needsUpdate = true;
    }
  }

  /** Sort the instances into cells: each cell a contiguous range of texture slots, its bounds. */
  build() {
    const n = this.count;
    const stride = TEXELS * 4;
    const pos = (i, k) => this.input[i * stride + 4 * k + 3];
    const min = [Infinity, Infinity, Infinity];
    const max = [-Infinity, -Infinity, -Infinity];
    for (let i = 0; i < n; i++) {
      for (let k = 0; k < 3; k++) {
        min[k] = Math.min(min[k], pos(i, k));
        max[k] = Math.max(max[k], pos(i, k));
      }
    }
    const ground = Math.max(1e-6, (max[0] - min[0]) * (max[2] - min[2]));
    const size = this.cellSize ?? Math.max(this.sphere.radius * 2, Math.sqrt(ground / this.targetCells));
    this.cellSizeUsed = size;
    const dims = [0, 1, 2].map((k) => Math.floor((max[k] - min[k]) / size) + 1);
    const keyOf = new Int32Array(n);
    for (let i = 0; i < n; i++) {
      const c = [0, 1, 2].map((k) => Math.min(dims[k] - 1, Math.floor((pos(i, k) - min[k]) / size)));
      keyOf[i] = (c[1] * dims[2] + c[2]) * dims[0] + c[0];
    }
    const sorted = Array.from({ length: n }, (_, i) => i).sort((a, b) => keyOf[a] - keyOf[b] || a - b);
    this.order = new Int32Array(n);
    const data = this.texture.image.data;
    this.cellList = [];
    const center = this.sphere.center;
    const c = new Vector3();
    for (let s = 0; s < n; s++) {
      const i = sorted[s];
      this.order[i] = s;
      data.set(this.input.subarray(i * stride, (i + 1) * stride), s * stride);
      let cell = this.cellList[this.cellList.length - 1];
      if (!cell || cell.key !== keyOf[i]) {
        cell = { key: keyOf[i], start: s, count: 0, box: new Box3(), scale: 0, bucket: -1 };
        this.cellList.push(cell);
      }
      cell.count++;
      // the instance's transform of the bounds sphere: centre M·c, radius r·(largest axis scale)
      const o = i * stride;
      const row = (r) => this.input.subarray(o + 4 * r, o + 4 * r + 4);
      const [r0, r1, r2] = [row(0), row(1), row(2)];
      c.set(
        r0[0] * center.x + r0[1] * center.y + r0[2] * center.z + r0[3],
        r1[0] * center.x + r1[1] * center.y + r1[2] * center.z + r1[3],
        r2[0] * center.x + r2[1] * center.y + r2[2] * center.z + r2[3],
      );
      const scale = Math.sqrt(Math.max(...[0, 1, 2].map((k) => r0[k] * r0[k] + r1[k] * r1[k] + r2[k] * r2[k])));
      const r = this.sphere.radius * scale;
      cell.box.expandByPoint(this._v.set(c.x - r, c.y - r, c.z - r)).expandByPoint(this._v.set(c.x + r, c.y + r, c.z + r));
      cell.scale = Math.max(cell.scale, scale);
    }
    this.texture.needsUpdate = true;
    for (const b of this.buckets) b.list.clear(); // every cell starts culled (bucket -1)
    this.refill = true; // every bucket's count and visibility from its (empty) lists on the next update
    for (const prop of this.props) this.#propCells(prop);
    this.dirty = false;
  }

  /** Per-cell switch distance factor for a camera: d' = d · (H'/H) · (tan(fov/2) / tan(fov'/2)) · (pixels / pixels'). */
  switchScale(camera, height) {
    const t = this.table;
    const fov = (deg) => Math.tan((deg * Math.PI) / 360);
    const theirs = camera.isPerspectiveCamera ? fov(camera.fov) / (camera.zoom || 1) : fov(t.fov_degrees);
    return (height / t.resolution) * (fov(t.fov_degrees) / theirs) * (t.pixels / this.pixels);
  }

  /**
   * Cull and switch every cell for `camera` and a viewport `height` pixels high; rewrite the slot
   * lists of the buckets whose cells changed. Returns the frame's figures: { cells, visibleCells,
   * instances, skinnedVertices, buckets: [{ level, influences, instances }], rewritten }.
   */
  update(camera, height) {
    if (this.dirty || !this.order) this.build();
    this.updateMatrixWorld();
    camera.updateMatrixWorld();
    this._m.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse).multiply(this.matrixWorld);
    this._frustum.setFromProjectionMatrix(this._m);
    const eye = this._v.setFromMatrixPosition(camera.matrixWorld).applyMatrix4(this._m.copy(this.matrixWorld).invert());
    const scale = this.switchScale(camera, height);
    const changed = this._changed;
    changed.clear();
    if (this.refill) this.#refill(changed);
    const { thresholds, best } = this;
    const cells = this.cellList;
    for (let c = 0; c < cells.length; c++) {
      const cell = cells[c];
      let choice = -1;
      cell.distance = null;
      if (this._frustum.intersectsBox(cell.box)) {
        // a row is eligible where distance · scale · cell.scale <= d: compare in the table's units
        const d = (cell.distance = cell.box.distanceToPoint(eye)) / (scale * cell.scale);
        choice = 0; // nothing eligible (a table without LOD 0 × 4 at 0): the first row
        for (let j = 0; j < thresholds.length && thresholds[j] <= d; j++) choice = best[j];
      }
      if (choice !== cell.bucket) {
        if (cell.bucket >= 0) {
          changed.add(cell.bucket);
          this.#move(c, cell, cell.bucket, false);
        }
        if (choice >= 0) {
          changed.add(choice);
          this.#move(c, cell, choice, true);
        }
        cell.bucket = choice;
      }
    }
    let uploaded = 0;
    for (const k of changed) uploaded += this.#flush(k);
    let instances = 0;
    let skinned = 0;
    for (const b of this.buckets) {
      instances += b.count;
      skinned += b.count * b.vertices;
    }
    const visibleCells = this.cellList.reduce((n, c) => n + (c.bucket >= 0 ? 1 : 0), 0);
    return {
      cells: this.cellList.length,
      visibleCells,
      instances,
      skinnedVertices: skinned,
      rewritten: changed.size,
      uploaded, // slot-list entries uploaded (4 bytes each)
      buckets: this.buckets.map((b) => ({ level: b.level, influences: b.influences, instances: b.count })),
      props: this.props.map((p) => ({ name: p.name, instances: p.drawn.reduce((n, x) => n + x, 0) })),
    };
  }

  // Cell c (index into cellList) joins (add) or leaves bucket k's list and its props' lists.
  #move(c, cell, k, add) {
    const list = this.buckets[k].list;
    if (add) list.add(cell.start, cell.count);
    else list.remove(cell.start, cell.count);
    for (const prop of this.props) {
      const n = prop.cells[2 * c + 1];
      if (!n) continue;
      if (add) prop.lists[k].add(prop.cells[2 * c], n);
      else prop.lists[k].remove(prop.cells[2 * c], n);
    }
  }

  // Every list emptied and refilled from the cells' current buckets (a prop attached after the first update).
  #refill(changed) {
    for (const b of this.buckets) b.list.clear();
    for (const prop of this.props) for (const list of prop.lists) list.clear();
    this.cellList.forEach((cell, c) => cell.bucket >= 0 && this.#move(c, cell, cell.bucket, true));
    this.buckets.forEach((_, k) => changed.add(k));
    this.refill = false;
  }

  // Bucket k's lists changed this frame: their instance counts, visibility and update ranges.
  #flush(k) {
    const b = this.buckets[k];
    let uploaded = b.list.flush();
    b.count = b.list.length;
    for (const m of b.meshes) {
      m.geometry.instanceCount = b.count;
      m.visible = b.count > 0;
    }
    for (const prop of this.props) {
      const list = prop.lists[k];
      uploaded += list.flush();
      const mesh = prop.meshes[k];
      mesh.geometry.instanceCount = list.length;
      mesh.visible = list.length > 0;
      prop.drawn[k] = list.length;
    }
    return uploaded;
  }

  /**
   * Compile every bucket's programs now (renderer.compile skips hidden meshes), not when a bucket
   * first draws; then draw `scene` once with every crowd mesh shown at no instances, which makes
   * three.js upload each geometry's buffers (the slot lists at their full size), the instance
   * texture and the bone texture, and bind each draw's attributes, drawing none of the crowd: the
   * frames after it upload only the slot-list entries that change.
   */
  compile(renderer, scene, camera) {
    if (this.dirty || !this.order) this.build();
    const meshes = [...this.buckets.flatMap((b) => b.meshes), ...this.props.flatMap((p) => p.meshes)];
    const saved = meshes.map((m) => [m.visible, m.geometry.instanceCount]);
    for (const m of meshes) m.visible = true;
    renderer.compile(scene, camera);
    for (const m of meshes) m.geometry.instanceCount = 0;
    renderer.render(scene, camera);
    meshes.forEach((m, k) => {
      [m.visible, m.geometry.instanceCount] = saved[k];
    });
  }

  /** The texture slot of instance i (after the first update or build()). */
  slotOf(i) {
    if (!this.order) this.build();
    return this.order[i];
  }

  /** The cells as built: [{ start, count, min, max, scale, bucket, distance }] (bucket -1: culled). */
  cellStates() {
    return this.cellList.map((c) => ({
      start: c.start,
      count: c.count,
      min: c.box.min.toArray(),
      max: c.box.max.toArray(),
      scale: c.scale,
      bucket: c.bucket,
      level: c.bucket >= 0 ? this.buckets[c.bucket].level : null,
      influences: c.bucket >= 0 ? this.buckets[c.bucket].influences : null,
      distance: c.distance,
    }));
  }

  dispose() {
    for (const b of this.buckets) for (const m of b.meshes) m.material.dispose();
    for (const p of this.props) for (const m of p.meshes) m.geometry.dispose();
    for (const p of this.props) p.material.dispose();
    this.texture.dispose();
  }
}

const CAPTURE_WIDTH = 1024;

/**
 * Read back what the GPU draws for instance `i` of `crowd` in the bucket of `level` and `influences`:
 * each primitive's skinned world-space positions (the crowd's transform aside), through the bucket's
 * own material path (instance texture, slot attribute, its BV_INFLUENCES), at scene time `time`.
 * Returns [{ name, count, positions: Float32Array(count × 3) }].
 */
export function readLodPositions(renderer, crowd, i, level, influences, time) {
  const bucket = crowd.buckets.find((b) => b.level === level && b.influences === influences);
  if (!bucket) throw new Error(`bonevat: the crowd has no bucket LOD ${level} × ${influences}`);
  const slot = crowd.slotOf(i);
  const scene = new Scene();
  const camera = new OrthographicCamera();
  const previous = [renderer.getRenderTarget(), crowd.bake.time];
  crowd.bake.time = time;
  const out = [];
  for (const mesh of bucket.meshes) {
    const count = mesh.geometry.attributes.position.count;
    const rows = Math.ceil(count / CAPTURE_WIDTH);
    const geometry = new InstancedBufferGeometry();
    for (const [name, attr] of Object.entries(mesh.geometry.attributes)) geometry.setAttribute(name, attr);
    geometry.setAttribute("bv_instance", new InstancedBufferAttribute(new Float32Array([slot]), 1));
    geometry.instanceCount = 1;
    const material = bucketMaterial(bucket.view, new MeshBasicMaterial());
    const skin = material.onBeforeCompile;
    material.onBeforeCompile = (shader, r) => {
      skin.call(material, shader, r);
      const vs = shader.vertexShader;
      const end = vs.lastIndexOf("}");
      shader.vertexShader =
        vs.slice(0, end).replace("void main() {", "flat out vec3 bv_capture;\nvoid main() {") +
        `  bv_capture = transformed;
  vec2 bv_px = vec2(float(gl_VertexID % ${CAPTURE_WIDTH}), float(gl_VertexID / ${CAPTURE_WIDTH})) + 0.5;
  gl_Position = vec4(bv_px / vec2(${CAPTURE_WIDTH}.0, ${rows}.0) * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}
`;
      const fs = shader.fragmentShader;
      const fend = fs.lastIndexOf("}");
      shader.fragmentShader = fs.slice(0, fend).replace("void main() {", "flat in vec3 bv_capture;\nvoid main() {") + "  gl_FragColor = vec4(bv_capture, 1.0);\n}\n";
    };
    const key = material.customProgramCacheKey;
    material.customProgramCacheKey = () => `${key.call(material)}|lodcapture:${rows}`;
    Object.assign(material, { depthTest: false, depthWrite: false, blending: NoBlending });
    const points = new Points(geometry, material);
    points.frustumCulled = false;
    scene.add(points);
    const target = new WebGLRenderTarget(CAPTURE_WIDTH, rows, { type: FloatType, format: RGBAFormat, minFilter: NearestFilter, magFilter: NearestFilter, depthBuffer: false });
    renderer.setRenderTarget(target);
    renderer.clear();
    renderer.render(scene, camera);
    const pixels = new Float32Array(4 * CAPTURE_WIDTH * rows);
    renderer.readRenderTargetPixels(target, 0, 0, CAPTURE_WIDTH, rows, pixels);
    scene.remove(points);
    const positions = new Float32Array(count * 3);
    for (let v = 0; v < count; v++) positions.set(pixels.subarray(4 * v, 4 * v + 3), 3 * v);
    out.push({ name: mesh.name, count, positions });
    target.dispose();
    material.dispose();
  }
  renderer.setRenderTarget(previous[0]);
  crowd.bake.time = previous[1];
  return out;
}
