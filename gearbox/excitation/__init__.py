"""Mesh excitation: contact length, offset and STE of each mesh as functions of the reference angle."""
