"""Core types and units: errors, cameras, the CPU G-buffer, line widths, shipped files.

Imports nothing else of npr_post; no OpenGL, OpenCV or OpenEXR."""
