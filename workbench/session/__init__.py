"""The session model and its on-disk format (DESIGN.md sections 2 and 6).

:class:`Session` is the model; :meth:`Session.create` and :meth:`Session.open` (or
:func:`create_session` and :func:`open_session`) make and open session folders;
:mod:`workbench.session.store` is their on-disk format; :mod:`workbench.session.calibration_io`
reads and writes OpenCV calibrations; :mod:`workbench.session.matte_import` turns a folder of
PNG mattes into a session.
"""

from workbench.session.model import Session, create_session, open_session
from workbench.session.store import SCHEMA, StoredArray

__all__ = ["Session", "StoredArray", "create_session", "open_session", "SCHEMA"]
