"""The analyst dashboard (``workbench serve``): Panel views over plain-Python models.

The state lives in small observable models that know no screen and are tested without a
browser (DESIGN.md section 2, napari's ``dims`` / ``viewer_model``):

- :mod:`~workbench.dashboard.timeline`: the frame stepper (current frame, play / pause,
  loop range), one per browser tab, shared by every panel of the tab;
- :mod:`~workbench.dashboard.model`: the tab's model (selected player, camera, method,
  the geometry and matrices the panels draw, annotation and track-correction commands)
  over a :class:`~workbench.dashboard.shared.SharedSession` shared by every tab of a
  session (the session reopened when another process changes it, caches, undo, the
  background re-match);
- :mod:`~workbench.dashboard.roots`: which session folders a browser may open.

The views (:mod:`~workbench.dashboard.app` and the ``*_view`` modules) only read the model
and send edits through its methods.
"""
