"""The panel layer: the state's values written back into the panel after a change (from
the controls' declarations: :func:`app.sandbox.panel.sync_panel`), and each new message as
a notification in the tabs of the sandbox."""

from __future__ import annotations

from app.sandbox.layers.context import DrawContext, Layer
from app.sandbox.messages import title
from app.sandbox.panel import sync_panel

__all__ = ["NoticesLayer", "PanelLayer"]


class PanelLayer(Layer):
    def draw(self, ctx: DrawContext) -> None:
        sync_panel(ctx.gui, ctx.snap)


class NoticesLayer(Layer):
    """Notifies each message once (messages are numbered: ``Snapshot.message_seq``)."""

    def __init__(self) -> None:
        self.seq = 0

    def draw(self, ctx: DrawContext) -> None:
        snap = ctx.snap
        if snap.message_seq == self.seq:
            return
        self.seq = snap.message_seq
        if not snap.message:
            return
        for client in ctx.target.clients():
            client.add_notification(title(snap.message), snap.message, auto_close_seconds=8.0,
                                    with_close_button=True)
        ctx.stats.notified = [*ctx.stats.notified[-19:], snap.message]
