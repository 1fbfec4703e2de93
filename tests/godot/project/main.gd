extends Node
## bonevat's run of real bakes in Godot: for each bake in res://job.json, load its GLB through
## GLTFDocument and its bone texture through Image.create_from_data (the bytes Godot's EXR loader
## makes; the loader itself is tried last), draw a MultiMesh with the bake's bonevat.gdshader, and
## print what came out as "BV|<label>|<key>|<part>|<parts>|<base64>":
##   info      JSON: the mesh's surface format, counts, the image's format and size
##   position, color, uv2, custom0   the mesh arrays Godot holds after its glTF import
##   texture   the image's bytes as Godot holds them
##   probe     the probe viewport's RGBA8 pixels: skinned positions, 24 bits per pixel (the probe
##             draws a points copy of the arrays above, uploaded again without compression)
##   probe-without-colors   the same with the MultiMesh's use_colors off (one bake)
##   silhouette  RGBA8 pixels of the unmodified shader drawing the GLB's own mesh (one bake)
##   readback  JSON: the read images' sizes and formats
## then "BV|frames|<ms>", "BV|bakes-done", "BV|exr-attempt", "BV|exr-result|..." and "BV|done".

## GLTFDocument's GLTF_IMPORT_FORCE_DISABLE_MESH_COMPRESSION: the "Force Disable Compression"
## import setting docs/engines/godot.md asks for.
const FORCE_DISABLE_MESH_COMPRESSION := 64
const CHUNK := 16384
## frames drawn before the viewports are read (the first compiles the shaders)
const FRAMES := 2


func _ready() -> void:
	var job: Dictionary = JSON.parse_string(FileAccess.get_file_as_string("res://job.json"))
	# Every bake's viewports are set up first and drawn in the same frames: the shaders compile once
	# each, and the frames are waited for once.
	var runs: Array[Dictionary] = []
	for bake: Dictionary in job["bakes"]:
		runs.append(_setup(bake))
	var t0 := Time.get_ticks_msec()
	for i in range(FRAMES):
		await RenderingServer.frame_post_draw
	print("BV|frames|%d" % (Time.get_ticks_msec() - t0))
	for run in runs:
		if not run.is_empty():
			_read(run)
	print("BV|bakes-done")
	# Last, as it may end the run: Godot's own EXR loader on the first bake's texture.
	var first: Dictionary = job["bakes"][0]
	print("BV|exr-attempt")
	var image := Image.new()
	var err := image.load_exr_from_buffer(FileAccess.get_file_as_bytes("res://" + first["exr"]))
	print("BV|exr-result|%d|%d|%d|%d" % [err, image.get_format(), image.get_width(), image.get_height()])
	print("BV|done")


func _emit(label: String, key: String, data: PackedByteArray) -> void:
	var text := Marshalls.raw_to_base64(data)
	var parts := maxi(1, ceili(text.length() / float(CHUNK)))
	for i in range(parts):
		print("BV|%s|%s|%d|%d|%s" % [label, key, i, parts, text.substr(i * CHUNK, CHUNK)])


func _fail(label: String, why: String) -> void:
	print("BV|%s|error|0|1|%s" % [label, Marshalls.utf8_to_base64(why)])


## Load one bake and set up its viewports; {} when something failed (reported).
func _setup(bake: Dictionary) -> Dictionary:
	var label: String = bake["label"]
	var doc := GLTFDocument.new()
	var state := GLTFState.new()
	var err := doc.append_from_file("res://" + bake["glb"], state, FORCE_DISABLE_MESH_COMPRESSION)
	if err != OK:
		_fail(label, "GLTFDocument.append_from_file: error %d" % err)
		return {}
	var scene := doc.generate_scene(state)
	var found := scene.find_children("*", "MeshInstance3D", true, false)
	if found.size() != 1:
		_fail(label, "generate_scene gave %d MeshInstance3D nodes" % found.size())
		return {}
	var mesh: ArrayMesh = (found[0] as MeshInstance3D).mesh
	var arrays := mesh.surface_get_arrays(0)
	var fmt := mesh.surface_get_format(0)

	# Image.load_exr_from_buffer ends this build (see _ready): the texels arrive as the bytes of the
	# image Godot's EXR loader makes (RGBAH or RGBAF, half subnormals zeroed), via create_from_data.
	var texels: Dictionary = bake["texels"]
	var image := Image.create_from_data(
		texels["width"], texels["height"], false, texels["format"],
		FileAccess.get_file_as_bytes("res://" + texels["file"])
	)
	var bones := ImageTexture.create_from_image(image)

	var info := {
		"class": mesh.get_class(),
		"surfaces": mesh.get_surface_count(),
		"format": fmt,
		"primitive": mesh.surface_get_primitive_type(0),
		"vertices": (arrays[Mesh.ARRAY_VERTEX] as PackedVector3Array).size(),
		"indices": (arrays[Mesh.ARRAY_INDEX] as PackedInt32Array).size(),
		"image_format": image.get_format(),
		"image_size": [image.get_width(), image.get_height()],
		"custom0": typeof(arrays[Mesh.ARRAY_CUSTOM0]),
	}
	print("BV|%s|info|0|1|%s" % [label, Marshalls.utf8_to_base64(JSON.stringify(info))])
	_emit(label, "position", (arrays[Mesh.ARRAY_VERTEX] as PackedVector3Array).to_byte_array())
	_emit(label, "color", (arrays[Mesh.ARRAY_COLOR] as PackedColorArray).to_byte_array())
	_emit(label, "uv2", (arrays[Mesh.ARRAY_TEX_UV2] as PackedVector2Array).to_byte_array())
	if typeof(arrays[Mesh.ARRAY_CUSTOM0]) == TYPE_PACKED_FLOAT32_ARRAY:
		_emit(label, "custom0", (arrays[Mesh.ARRAY_CUSTOM0] as PackedFloat32Array).to_byte_array())
	_emit(label, "texture", image.get_data())

	# The probe: the same vertex arrays drawn as points (one per vertex, no index), their custom
	# formats kept, with the probe variant of the bake's shader.
	var point_arrays := arrays.duplicate()
	point_arrays[Mesh.ARRAY_INDEX] = null
	var points := ArrayMesh.new()
	var custom_bits := 0
	for c in range(4):
		var shift := Mesh.ARRAY_FORMAT_CUSTOM0_SHIFT + c * Mesh.ARRAY_FORMAT_CUSTOM_BITS
		custom_bits |= fmt & (Mesh.ARRAY_FORMAT_CUSTOM_MASK << shift)
	points.add_surface_from_arrays(Mesh.PRIMITIVE_POINTS, point_arrays, [], {}, custom_bits)
	var probe: Dictionary = bake["probe"]
	var probe_material := _material(bake["probe_shader"], bones)
	probe_material.set_shader_parameter("bv_probe_time", probe["time"])
	probe_material.set_shader_parameter("bv_probe_size", Vector2i(probe["width"], probe["height"]))
	probe_material.set_shader_parameter("bv_probe_vertices", info["vertices"])
	probe_material.set_shader_parameter("bv_probe_lut", PackedFloat32Array(probe["lut"]))
	var probe_view := _viewport(probe["width"], probe["height"], points, probe_material, probe["custom"])
	var plain_view: SubViewport = null
	if bake.get("probe_without_colors", false):
		plain_view = _viewport(probe["width"], probe["height"], points, probe_material, probe["custom"], false)
	var run := {"label": label, "probe": probe_view, "plain": plain_view, "scene": scene}
	# The bake's shader as it ships, on the GLB's own triangles: a silhouette.
	if bake.has("silhouette"):
		var look: Dictionary = bake["silhouette"]
		var look_view := _viewport(
			look["width"], look["height"], mesh, _material(bake["shader"], bones), look["custom"]
		)
		var camera := Camera3D.new()
		camera.projection = Camera3D.PROJECTION_ORTHOGONAL
		camera.size = look["size"]
		camera.near = 0.05
		camera.far = 100.0
		camera.position = Vector3(look["center"][0], look["center"][1], look["center"][2] + 10.0)
		look_view.add_child(camera)
		camera.current = true
		run["silhouette"] = look_view
	return run


func _read(run: Dictionary) -> void:
	var label: String = run["label"]
	var pixels: Image = run["probe"].get_texture().get_image()
	var shape := {"probe": [pixels.get_width(), pixels.get_height(), pixels.get_format()]}
	_emit(label, "probe", pixels.get_data())
	if run["plain"] != null:
		_emit(label, "probe-without-colors", run["plain"].get_texture().get_image().get_data())
	if run.has("silhouette"):
		var sil: Image = run["silhouette"].get_texture().get_image()
		shape["silhouette"] = [sil.get_width(), sil.get_height(), sil.get_format()]
		_emit(label, "silhouette", sil.get_data())
	print("BV|%s|readback|0|1|%s" % [label, Marshalls.utf8_to_base64(JSON.stringify(shape))])


func _material(path: String, bones: Texture2D) -> ShaderMaterial:
	var shader := Shader.new()
	shader.code = FileAccess.get_file_as_string("res://" + path)
	var material := ShaderMaterial.new()
	material.shader = shader
	material.set_shader_parameter("bv_bones", bones)
	return material


## A SubViewport of its own world with a MultiMesh of `mesh`, one instance per entry of `custom`
## (the playback (clip, start, speed, loop), packed by bonevat_playback), identity transforms, drawn with
## `material`; instance colours white unless `colors` is false. A camera is added (the probe
## writes POSITION itself; culling needs one).
func _viewport(
	width: int, height: int, mesh: Mesh, material: ShaderMaterial, custom: Array, colors := true
) -> SubViewport:
	var view := SubViewport.new()
	view.size = Vector2i(width, height)
	view.own_world_3d = true
	view.transparent_bg = true
	view.msaa_3d = Viewport.MSAA_DISABLED
	view.render_target_update_mode = SubViewport.UPDATE_ONCE
	var multimesh := MultiMesh.new()
	multimesh.transform_format = MultiMesh.TRANSFORM_3D
	multimesh.use_custom_data = true
	# The Compatibility renderer multiplies COLOR by the instance colour (scene.glsl,
	# color_interp *= instance_color); without use_colors that factor is not white.
	multimesh.use_colors = colors
	multimesh.mesh = mesh
	multimesh.instance_count = custom.size()
	multimesh.custom_aabb = AABB(Vector3(-1000, -1000, -1000), Vector3(2000, 2000, 2000))
	for i in range(custom.size()):
		multimesh.set_instance_transform(i, Transform3D.IDENTITY)
		var c: Array = custom[i]
		multimesh.set_instance_custom_data(i, bonevat_playback(int(c[0]), c[1], c[2], c[3] > 0.5))
		if colors:
			multimesh.set_instance_color(i, Color(1, 1, 1, 1))
	var node := MultiMeshInstance3D.new()
	node.multimesh = multimesh
	node.material_override = material
	view.add_child(node)
	var camera := Camera3D.new()
	camera.position = Vector3(0, 0, 50)
	camera.far = 200.0
	view.add_child(camera)
	camera.current = true
	add_child(view)
	return view


# bonevat_playback: docs/engines/godot.md's helper, verbatim (tests/test_godot_run.py checks)
## The INSTANCE_CUSTOM (or bv_playback) value for an instance playing `clip` from `start`
## (seconds of the shader's TIME) at `speed`: (clip * 2 + loop, start's coarse part, its
## remainder, speed). The coarse part is a multiple of `step` with at most 11 significant bits,
## exact in the half floats the Compatibility renderer stores; the remainder, in [0, step),
## keeps 11 bits of its own: start within 1 ms for |start| < 4096 s.
func bonevat_playback(clip: int, start: float, speed: float, loop: bool) -> Color:
	assert(clip >= 0 and clip < 1024 and absf(start) < 32768.0)
	var step := 2.0
	while absf(start) >= step * 2048.0:
		step *= 2.0
	var coarse := floorf(start / step) * step
	return Color(clip * 2 + int(loop), coarse, start - coarse, speed)
# end bonevat_playback
