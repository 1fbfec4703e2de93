extends RefCounted
## bonevat's mesh LODs as Godot visibility ranges (docs/engines/godot.md, "Mesh LODs").
##
##   const BonevatLods := preload("res://hero/shaders/godot/bonevat_lods.gd")
##   var meta: Dictionary = JSON.parse_string(FileAccess.get_file_as_string("res://hero/bonevat.json"))
##   var ranges := BonevatLods.ranges(meta, get_viewport().size.y, camera.fov)
##   BonevatLods.apply(ranges, {0: hero_lod0, 1: hero_lod1, 2: hero_lod2})
##
## ranges() turns bonevat.json's mesh_lods.switch rows into one visibility range per level drawn:
## the switch distance d of each level rescaled to this camera, d' = d · (H' / H) · tan(φ / 2) /
## tan(φ' / 2) · (pixels / p'), LOD 0 from 0 and the last level to no end. A level whose distance is
## beyond a coarser level's is never the one to draw and gets no range. `margin` (hysteresis, with
## the fade disabled) and `radius` (how far nearer than the node's AABB centre a drawn character may
## stand: a MultiMesh cell's half-diagonal) move every switch out, so a level is never drawn nearer
## than its distance. Godot measures from the camera to the centre of the node's world AABB: give
## the levels of one character the same custom_aabb (its animated box).


## The schemas this script reads; another is refused (push_error, no ranges).
const SCHEMAS := ["bonevat/1", "bonevat/2"]


## The switch rows for the most influences (a shader that skins with all the bake holds), levels
## >= 1, in level order; [] when the metadata has none.
static func switch_rows(meta: Dictionary) -> Array:
	var lods: Dictionary = meta.get("mesh_lods", {})
	var switch: Dictionary = lods.get("switch", {})
	var rows: Array = switch.get("rows", []).filter(func(r: Dictionary) -> bool: return int(r["level"]) >= 1)
	if rows.is_empty():
		return []
	var most := 0
	for r: Dictionary in rows:
		most = maxi(most, int(r["influences"]))
	rows = rows.filter(func(r: Dictionary) -> bool: return int(r["influences"]) == most)
	rows.sort_custom(func(a: Dictionary, b: Dictionary) -> bool: return int(a["level"]) < int(b["level"]))
	return rows


## [[level, d'], ...] of the levels drawn, in order, for a view `height` pixels tall with vertical
## field of view `fov_degrees` and a budget of `pixels` (0: the metadata's).
static func chain(meta: Dictionary, height: float, fov_degrees: float, pixels := 0.0) -> Array:
	var switch: Dictionary = meta["mesh_lods"]["switch"]
	var budget: float = switch["pixels"] if pixels <= 0.0 else pixels
	var scale: float = (
		(height / float(switch["resolution"]))
		* (tan(deg_to_rad(float(switch["fov_degrees"])) / 2.0) / tan(deg_to_rad(fov_degrees) / 2.0))
		* (float(switch["pixels"]) / budget)
	)
	var out: Array = []
	var nearest := INF
	var rows := switch_rows(meta)
	rows.reverse()
	for r: Dictionary in rows:
		var d: float = float(r["distance"]) * scale
		if d < nearest:
			nearest = d
			out.push_front([int(r["level"]), d])
	return out


## One {level, begin, end, margin} per level drawn (end 0: no end); [] with an error for a file
## this script cannot read.
static func ranges(
	meta: Dictionary, height: float, fov_degrees: float, pixels := 0.0, margin := 0.0, radius := 0.0
) -> Array:
	if not SCHEMAS.has(meta.get("schema")):
		push_error("bonevat.json: schema %s is not one this script reads (%s)" % [meta.get("schema"), SCHEMAS])
		return []
	if switch_rows(meta).is_empty():
		push_error("bonevat.json: no mesh_lods.switch rows (a bake with mesh LODs and their error)")
		return []
	var steps := chain(meta, height, fov_degrees, pixels)
	var out: Array = []
	var begin := 0.0
	var level := 0
	for step: Array in steps:
		var edge: float = step[1] + radius + margin
		out.append({"level": level, "begin": begin, "end": edge, "margin": margin})
		begin = edge
		level = step[0]
	out.append({"level": level, "begin": begin, "end": 0.0, "margin": margin})
	return out


## Set each range on its level's node ({level: GeometryInstance3D}); a node whose level gets no
## range (never the level to draw) is hidden.
static func apply(level_ranges: Array, nodes: Dictionary) -> void:
	var drawn := {}
	for r: Dictionary in level_ranges:
		drawn[r["level"]] = true
		var node: GeometryInstance3D = nodes.get(r["level"])
		if node == null:
			continue
		node.visibility_range_begin = r["begin"]
		node.visibility_range_end = r["end"]
		node.visibility_range_begin_margin = r["margin"]
		node.visibility_range_end_margin = r["margin"]
		node.visibility_range_fade_mode = GeometryInstance3D.VISIBILITY_RANGE_FADE_DISABLED
	for level in nodes:
		if not drawn.has(level):
			(nodes[level] as GeometryInstance3D).visible = false
