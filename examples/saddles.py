"""A scene built in code and its critical points: the paper's two obstacles (Fig. 1, 3).

Two unit sources at (+-0.1, 0) and a harmonic goal at (0, 1) (the paper's eq. 3, 4 with its
goal mirrored to y = +1): at k_t = 0 one saddle on the axis, at (0, 1 - sqrt(1.01)); the
vortices (k_t = 1, both counter-clockwise) move it off the axis, to about (0.0025, -0.0025).

    python examples/saddles.py
"""

import qhcore as qh

scene = qh.parse_scene({
    "name": "two close obstacles",
    "bounds": [[-1.0, -1.0], [1.0, 1.5]],
    "goal": {"position": [0.0, 1.0], "model": "harmonic"},
    "obstacles": [{"position": [-0.1, 0.0], "radius": 0.02},
                  {"position": [0.1, 0.0], "radius": 0.02}],
})

for k_t in (0.0, 1.0):
    field = qh.compile_field(scene, k_t=k_t)
    for cp in qh.find_critical_points(field, scene.bounds):
        x, y = (round(float(c), 12) + 0.0 for c in cp.position)  # (+ 0.0: no "-0.0")
        print(f"k_t = {k_t:g}: {cp.kind} at ({x:.12f}, {y:.12f}), "
              f"eigenvalues {cp.eigenvalues.real.round(3).tolist()}")
