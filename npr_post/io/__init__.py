"""Files: meshes in, G-buffer EXRs in and out (ours and other tools'), output images, atomic
writes."""
