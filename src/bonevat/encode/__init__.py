"""Encoding: bone transforms into texels, skins into vertex attributes, texels into a texture."""
