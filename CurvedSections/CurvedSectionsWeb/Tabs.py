"""One session, one controlling tab: the server holds one scene, so a second browser tab is read-only.

Each tab draws an id when its page mounts (client-only state cs_tabId) and claims the session; the first claim
makes it the owner (cs_ownerTab). Every other tab shows a veil over the page (Page: #cs-read-only) that takes
its clicks, with a "Take control" button that makes it the owner. When a tab closes (trame's client_exited),
the remaining tabs are asked to claim again: the first to answer controls the session.
"""

from __future__ import annotations


class TabOwnership:
    def __init__(self, app):
        self.app = app
        self.triggers = None  # the page's ClientTriggers (Page.tabTriggers)
        state = app.state
        state.cs_tabId = ""  # declared for every page, then each page's own
        state.client_only("cs_tabId")
        state.cs_ownerTab = None
        app.server.trigger("cs_claimTab")(self.claim)
        app.server.controller.on_client_exited.add(self._onTabClosed)

    def claim(self, tabId, force: bool = False) -> None:
        """The tab tabId controls the session if none does yet, or if it asks to (force)."""
        if tabId and (force or not self.app.state.cs_ownerTab):
            with self.app.state:
                self.app.state.cs_ownerTab = str(tabId)

    def _onTabClosed(self, *_args, **_kwargs) -> None:
        with self.app.state:
            self.app.state.cs_ownerTab = None
        if self.triggers is not None:
            self.triggers.call("claim")
