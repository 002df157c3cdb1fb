"""``kinectd view``: the browser viewer (one static page, one WebSocket; no build step, no CDN)."""

from .server import Viewer

__all__ = ["Viewer"]
