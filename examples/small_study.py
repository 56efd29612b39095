"""A small parameter study built in code: how often do robots reach the goal as k_t grows?

Six starts behind the obstacles of fig4_holonomic_trapped_kt0, k_t = 0, 0.25 and 0.5. At
k_t = 0 the start on the axis is caught by the saddle; once the vortices move the saddle
off the axis every start goes round. Fractions come with 95 % Wilson intervals.

    python examples/small_study.py
"""

import qhcore as qh

study = qh.parse_study({
    "name": "k_t against the saddle",
    "scene": "fig4_holonomic_trapped_kt0",
    "duration": 30.0,
    "dt": 0.02,
    "parameters": {"field.k_t": [0.0, 0.25, 0.5]},
    "starts": {"kind": "grid", "region": [[-0.5, -1.6], [0.5, -1.2]], "nx": 3, "ny": 2},
})
result = qh.run_study(qh.plan_study(study))

print(f"{result.n_runs} runs")
for group in result.summary["groups"]:
    reached = group["fractions"]["reached_goal"]
    print(f"k_t = {group['parameters']['field.k_t']:.2f}: reached the goal "
          f"{group['counts']['reached_goal']} of {group['n']} "
          f"({reached['fraction']:.2f}, 95 % interval {reached['low']:.2f} to "
          f"{reached['high']:.2f}), stuck {group['counts']['stuck']}")
