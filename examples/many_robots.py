"""Many robots at once and every robot's outcome.

fig4_holonomic_trapped_kt0 (k_t = 0): a row of starts behind the two obstacles. The
robot on the symmetry axis runs into the saddle in front of the obstacles, at about
(0, -0.64), and is stuck there; the others slide round and reach the goal.

    python examples/many_robots.py
"""

import numpy as np

import qhcore as qh

world = qh.build_world(qh.resolve_scene("fig4_holonomic_trapped_kt0"))
starts = np.stack((np.linspace(-0.4, 0.4, 5), np.full(5, -1.5)), axis=-1)
runs = qh.simulate_many(world, starts, duration=30.0, dt=0.02, stuck_kinds=True)

assert runs.stuck is not None
for start, outcome, time, end, kind in zip(starts, runs.names(), runs.time,
                                           runs.final_position, runs.stuck.names(),
                                           strict=True):
    why = f" (at a {kind})" if kind else ""
    print(f"start ({start[0]:+.1f}, {start[1]:.1f}): {outcome}{why} after {time:.2f} s, "
          f"at ({end[0]:+.3f}, {end[1]:+.3f})")
print("counts:", runs.counts())
