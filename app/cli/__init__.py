"""The ``qh-sandbox`` command line: argument parsing and the headless subcommands.

It imports the sandbox (``app.sandbox``) only for ``serve``; the sandbox never imports it.
"""
