extends Node
## bonevat's mesh-LOD visibility ranges in a real Godot, set by the helper a LOD bake ships
## (shaders/godot/bonevat_lods.gd, here res://bonevat_lods.gd) from the bake's res://bonevat.json:
## for each chain of res://lods.json (a margin, a box centre), BonevatLods.ranges() for this camera,
## printed as "BV|ranges|<chain>|<JSON>", and one MeshInstance3D per level (an unlit quad, side by
## side from the chain's x0, its geometry lifted above the node's origin) given its range by
## BonevatLods.apply() and a custom_aabb centred on the chain's centre (as a character's LOD nodes
## share one box). A camera moves along the path, level with the quads; after each move, once
## drawn, "BV|vis|<step>|<indices of the quads drawn>" read off the pixels at each quad's centre
## (quads numbered chain by chain, level by level); then "BV|done". Before the path, the
## helper's ranges for each of the job's "extra" metadata, "BV|extra|<JSON>".

const BonevatLods := preload("res://bonevat_lods.gd")
const FRAMES_PER_STEP := 2


func _ready() -> void:
	var job: Dictionary = JSON.parse_string(FileAccess.get_file_as_string("res://lods.json"))
	var view := SubViewport.new()
	view.size = Vector2i(int(job["width"]), int(job["height"]))
	view.own_world_3d = true
	view.msaa_3d = Viewport.MSAA_DISABLED
	view.render_target_update_mode = SubViewport.UPDATE_ALWAYS
	add_child(view)
	var camera := Camera3D.new()
	camera.fov = job["fov"]
	camera.far = 1000.0
	view.add_child(camera)
	camera.current = true
	var meta: Dictionary = JSON.parse_string(FileAccess.get_file_as_string("res://bonevat.json"))
	var quads: Array[MeshInstance3D] = []
	var lift: float = job["lift"]
	for c in range(job["chains"].size()):
		var chain: Dictionary = job["chains"][c]
		var level_ranges := BonevatLods.ranges(meta, float(job["height"]), job["fov"], 0.0, chain["margin"])
		print("BV|ranges|%d|%s" % [c, JSON.stringify(level_ranges, "", true, true)])
		var nodes := {}
		var x: float = chain["x0"]
		for r: Dictionary in level_ranges:
			var mesh := QuadMesh.new()
			mesh.size = Vector2(job["quad"], job["quad"])
			mesh.center_offset = Vector3(0, lift, 0)
			var material := StandardMaterial3D.new()
			material.shading_mode = BaseMaterial3D.SHADING_MODE_UNSHADED
			material.albedo_color = Color(1, 1, 1)
			mesh.material = material
			var node := MeshInstance3D.new()
			node.mesh = mesh
			node.position = Vector3(x, 0, 0)
			# the box Godot culls with and measures the visibility range to: centred on the chain
			var local: Vector3 = Vector3(chain["centre_x"] - x, lift, 0)
			node.custom_aabb = AABB(local - Vector3(0.5, 0.5, 0.5), Vector3(1, 1, 1))
			view.add_child(node)
			quads.append(node)
			nodes[r["level"]] = node
			x += 1.0
		BonevatLods.apply(level_ranges, nodes)
	# the helper on other metadata: its chain (a level beyond a coarser one's distance dropped),
	# and a schema it does not read (an error, no ranges)
	for extra: Dictionary in job["extra"]:
		var got := BonevatLods.ranges(extra, float(job["height"]), job["fov"])
		print("BV|extra|%s" % JSON.stringify(got, "", true, true))
	var path: Array = job["path"]
	for step in range(path.size()):
		camera.position = Vector3(0, lift, path[step])
		for i in range(FRAMES_PER_STEP):
			await RenderingServer.frame_post_draw
		var image := view.get_texture().get_image()
		var drawn: PackedStringArray = []
		for i in range(quads.size()):
			var centre := quads[i].position + Vector3(0, lift, 0)
			var pixel := camera.unproject_position(centre)
			var c := image.get_pixel(int(pixel.x), int(pixel.y))
			if c.r > 0.5:
				drawn.append(str(i))
		print("BV|vis|%d|%s" % [step, ",".join(drawn)])
	print("BV|done")
