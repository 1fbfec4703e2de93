"""Reading and writing files: glTF in and out, EXR textures, bonevat.json metadata."""
