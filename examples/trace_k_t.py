"""The critical points of the default scene followed as k_t runs from 0 to 1.

fig4_holonomic_go_round: two weak sources (q = 0.2) between the robot and a quasi-harmonic
goal. As k_t grows the off-axis saddle and the goal's stable node approach each other and
meet near k_t = 0.63, where both vanish (a saddle-node fold).

    python examples/trace_k_t.py
"""

import qhcore as qh

scene = qh.resolve_scene("fig4_holonomic_go_round")
trace = qh.trace_critical_points(scene, "field.k_t", (0.0, 1.0), steps=50)

for i, branch in enumerate(trace.branches):
    (x0, y0), (x1, y1) = branch.positions[0], branch.positions[-1]
    print(f"branch {i}: {branch.kind}, k_t {branch.values[0]:.4f} -> {branch.values[-1]:.4f},"
          f" ({x0:.4f}, {y0:.4f}) -> ({x1:.4f}, {y1:.4f}), ends at: {branch.ends}")
for event in trace.events:
    x, y = event.position
    print(f"event: {event.kind} at k_t = {event.value:.4f}, ({x:.4f}, {y:.4f}): "
          f"branches {list(event.branches)} {event.change}")
