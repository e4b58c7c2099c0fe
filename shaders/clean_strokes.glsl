// clean_strokes: the host pass's keep mask applied to a line map (the labelling of strokes is
// on the host: npr_post/nodes/clean_strokes.py, which is also the CPU twin).
//   edges = clamp(lines, 0, 1)·keep,  edge_type = clamp(line_type, 0, 1)·keep

void clean_strokes(in float lines, in vec4 line_type, in float keep, out float edges, out vec4 edge_type) {
    float k = clamp(npr_finite(keep), 0.0, 1.0);
    edges = clamp(npr_finite(lines), 0.0, 1.0) * k;
    edge_type = clamp(npr_finite(line_type), 0.0, 1.0) * k;
}
