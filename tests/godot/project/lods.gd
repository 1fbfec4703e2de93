extends Node
## bonevat's mesh-LOD visibility ranges in a real Godot: one MeshInstance3D per level (an unlit
## quad each, side by side, its geometry lifted above the node's origin), each with the
## visibility range res://lods.json gives (bonevat.engines.lod_switch.godot_ranges) and a
## custom_aabb centred on its chain's centre (as a character's LOD nodes share one box), and a
## camera that moves along the path given, level with the quads. After each move, once drawn, it
## prints "BV|vis|<step>|<indices of the quads drawn, comma separated>", read off the viewport's
## pixels at each quad's centre; then "BV|done".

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
	var quads: Array[MeshInstance3D] = []
	for q: Dictionary in job["quads"]:
		var mesh := QuadMesh.new()
		mesh.size = Vector2(q["size"], q["size"])
		mesh.center_offset = Vector3(0, q["lift"], 0)
		var material := StandardMaterial3D.new()
		material.shading_mode = BaseMaterial3D.SHADING_MODE_UNSHADED
		material.albedo_color = Color(1, 1, 1)
		mesh.material = material
		var node := MeshInstance3D.new()
		node.mesh = mesh
		node.position = Vector3(q["x"], 0, 0)
		# the box Godot culls with and measures the visibility range to: centred on the chain
		var half := 0.5
		node.custom_aabb = AABB(
			Vector3(q["centre_x"] - q["x"] - half, q["lift"] - half, -half), Vector3(2 * half, 2 * half, 2 * half)
		)
		node.visibility_range_begin = q["begin"]
		node.visibility_range_end = q["end"]
		node.visibility_range_begin_margin = q["margin"]
		node.visibility_range_end_margin = q["margin"]
		view.add_child(node)
		quads.append(node)
	var path: Array = job["path"]
	for step in range(path.size()):
		camera.position = Vector3(0, job["eye_height"], path[step])
		for i in range(FRAMES_PER_STEP):
			await RenderingServer.frame_post_draw
		var image := view.get_texture().get_image()
		var drawn: PackedStringArray = []
		for i in range(quads.size()):
			var centre := quads[i].position + Vector3(0, job["quads"][i]["lift"], 0)
			var pixel := camera.unproject_position(centre)
			var c := image.get_pixel(int(pixel.x), int(pixel.y))
			if c.r > 0.5:
				drawn.append(str(i))
		print("BV|vis|%d|%s" % [step, ",".join(drawn)])
	print("BV|done")
