"""The viser sandbox: server, per-tab state, panel, drawing, drags and the update loop.

Nothing here imports the command line (``app.cli``): the server reports a bad scene or a
busy port as :class:`app.sandbox.server.ServeError`, which ``serve`` turns into a usage
error.
"""
