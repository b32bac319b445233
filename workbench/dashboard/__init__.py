"""The analyst dashboard (``workbench serve``): Panel views over plain-Python models.

The state lives in small observable models that know no screen and are tested without a
browser (DESIGN.md section 2, napari's ``dims`` / ``viewer_model``):

- :mod:`~workbench.dashboard.timeline`: the frame stepper (current frame, play / pause,
  loop range), one per browser tab, shared by every panel of the tab;
- :mod:`~workbench.dashboard.model`: the tab's model (selected player, camera, method,
  the geometry and matrices the panels draw, annotation and track-correction commands)
  over a :class:`~workbench.dashboard.shared.SharedSession` shared by every tab of a
  session;
- :mod:`~workbench.dashboard.events`: the observable both build on, and
  :func:`~workbench.dashboard.events.subscribe`, with which each view connects itself to
  the events it shows;
- :mod:`~workbench.dashboard.roots`: which session folders a browser may open.

What every tab of a session shares, one concept a module:

- :mod:`~workbench.dashboard.registry`: one shared session per folder per process;
- :mod:`~workbench.dashboard.shared`: the session, reopened when another process changes
  it, and its writes (retried on a conflict);
- :mod:`~workbench.dashboard.hulls`: the tracks, component voxels and meshes;
- :mod:`~workbench.dashboard.matching_cache`: the matches, one track's matrices, the
  libraries, the judge;
- :mod:`~workbench.dashboard.lru`: the one bounded cache all of them use;
- :mod:`~workbench.dashboard.prefetch`: meshes made ahead in a background thread;
- :mod:`~workbench.dashboard.corrections`: track corrections and undo, through
  :func:`workbench.reconstruct.tracks.correct_tracks` (the command line's code path);
- :mod:`~workbench.dashboard.rematch`: the background re-match after a correction.

The views (the ``*_view`` modules and :mod:`~workbench.dashboard.view3d`) only read the
model, redraw on its events and send edits through its methods;
:mod:`~workbench.dashboard.app` lays them out (with the header, status line and playback
clock) and :mod:`~workbench.dashboard.server` serves the page.
:mod:`~workbench.dashboard.browser` drives a served dashboard in headless Chromium (the
browser tests, ``bench/dashboard.py``).
"""
