"""The 3-D view (hull meshes and proxies of the frame) and the matched pose beside the hull."""

from __future__ import annotations

import panel as pn

from workbench.dashboard.events import subscribe
from workbench.dashboard.render import encode_jpeg, render_overview, render_pose
from workbench.dashboard.timeline_view import caption
from workbench.dashboard.widgets import FrameImage

__all__ = ["SceneView", "PoseView", "SCENE_SIZE", "POSE_SIZE"]

SCENE_SIZE = (440, 300)
POSE_SIZE = (270, 300)


class SceneView:
    """The frame's hulls and proxies; redrawn on a frame step, a new selection or method, new data."""

    def __init__(self, model, size=SCENE_SIZE):
        self.model = model
        self.size = size
        self.follow = pn.widgets.Checkbox(name="follow selected", value=False, width=130)
        self.image = FrameImage(css_name="wb-3d", width=size[0], height=size[1])
        self.cap = pn.pane.HTML("", width=size[0])
        self.follow.param.watch(lambda e: self.update(), "value")
        subscribe(model.timeline, "frame", "3-D view", self.update, model.status)
        subscribe(model, ("selected", "method", "data"), "3-D view", self.update, model.status)
        self.panel = pn.Column(pn.Row(pn.pane.HTML("<b>3-D: hulls and proxies</b>", width=200), self.follow),
                               self.image, self.cap, width=size[0] + 10)

    def update(self) -> None:
        m = self.model
        t = m.frame
        items = m.scene_items(t)
        follow = None
        if self.follow.value and m.selected is not None and m.tracks is not None:
            follow = m.tracks.centroid[t, m.tracks.index(m.selected)]
        img = render_overview(items, self.size, follow=follow)
        self.image.show(encode_jpeg(img, 88), t, alt=f"3-D frame {t}")
        self.cap.object = caption(f"frame {t} · {len(items['meshes'])} hulls (coarse), {len(items['proxies'])} "
                                  f"proxies · selected: full colour, black proxy", t, "wb-3d-caption")


class PoseView:
    """The selected player's hull beside its matched pose; redrawn like :class:`SceneView`."""

    def __init__(self, model, size=POSE_SIZE):
        self.model = model
        self.size = size
        self.image = FrameImage(css_name="wb-pose", width=size[0], height=size[1])
        self.cap = pn.pane.HTML("", width=size[0])
        self.panel = pn.Column(pn.pane.HTML("<b>Hull | matched pose</b>"), self.image, self.cap, width=size[0] + 10)
        subscribe(model.timeline, "frame", "pose view", self.update, model.status)
        subscribe(model, ("selected", "method", "data"), "pose view", self.update, model.status)

    def update(self) -> None:
        m = self.model
        t = m.frame
        items = m.pose_items(None, t)
        img = render_pose(items, self.size)
        self.image.show(encode_jpeg(img, 88), t, alt=f"pose frame {t}")
        if items is None:
            text = f"frame {t} · no player selected"
        else:
            hull = "hull" if items["hull"] is not None else "no hull this frame"
            text = f"track {items['track_id']} · frame {t} · {hull} | {items['label']} ({items['method']})"
        self.cap.object = caption(text, t, "wb-pose-caption")
