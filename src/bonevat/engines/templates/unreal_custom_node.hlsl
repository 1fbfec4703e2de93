// bonevat @VERSION@: body of the Custom material expression that skins bake "@NAME@" in Unreal Engine.
// Paste it into a Custom node's Code; Include File Paths: the folder's Bonevat.ush under a virtual
// shader path (e.g. /Project/Bonevat/Bonevat.ush; docs/engines/unreal.md shows the mapping).
// Output Type: CMOT Float 3 (the World Position Offset before Transform Vector Local → World).
// Inputs, in this order and with these names:
//   Position  Pre-Skinned Local Position           (float3)
//   Normal    Pre-Skinned Local Normal             (float3)
//   Color     Vertex Color, RGBA                   (float4: w0, w1, w2, i0)
//   UV1       Texture Coordinate, Coordinate Index 1 (float2: packed indices)
//   UV2       @UV2@
//   Playback  PerInstanceCustomData 0..3, appended  (float4: clip, start, speed, loop)
//   Time      Time                                  (float; the previous frame's in the velocity pass)
//   bv_bones  Texture Object of the bone texture (Compression Settings: @COMPRESSION@, sRGB off,
//             Mip Gen Settings: NoMipmaps, Filter: Nearest)
// Additional Outputs: SkinnedNormal (CMOT Float 3), the local-space normal.
// The bake is in glTF space; Unreal's glTF import stores (x, y, z) as BV_UNREAL_SCALE · (x, z, y):
// bv_from_unreal / bv_to_unreal (Bonevat.ush) carry a vertex there and the skinned result back.
float3 bv_p, bv_n, bv_t;
bv_skin(bv_bones, bv_from_unreal(Position), bv_from_unreal_direction(Normal), float3(0.0, 0.0, 1.0), Color,
        UV1, UV2, (int)(Playback.x + 0.5), bv_clip_time(Time, Playback.y, Playback.z), Playback.w > 0.5,
        bv_p, bv_n, bv_t);
SkinnedNormal = bv_to_unreal_direction(bv_n);
return bv_to_unreal(bv_p) - Position;
