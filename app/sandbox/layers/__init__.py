"""The sandbox's drawing layers, one module each; the loop (:mod:`app.sandbox.loop`) says
which to redraw after what changed and calls them inside ``atomic()``.

Each layer owns its scene nodes (or panel outputs) and draws from one
:class:`~app.sandbox.layers.context.DrawContext`: the snapshot of the state, the field
frame shown and what changed. None computes the field (the compute pool did); none keeps
a server: a layer draws on any :class:`viser.SceneApi`, so each is tested on a bare
``viser.ViserServer``.
"""
