"""Hard bounds of the workbench's parameters, shared by the dataclasses and the command line.

Values outside them are refused before any work starts (a synthetic scene of 100,000
players would run for minutes and fill the memory before failing).
"""

MAX_PLAYERS = 100        #: actors a synthetic pitch takes (a rugby scene has 30, the paper's 29)
MAX_FRAMES = 100_000     #: frames of a synthetic scene (about an hour at 25 Hz)
MIN_CAMERAS = 2          #: cameras of a rig (a hull needs two views at least)
MAX_CAMERAS = 64         #: cameras of a rig
