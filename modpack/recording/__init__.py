"""Recording: `modpack record` keeps every stream of a teleoperation run as zarr episodes.

A main recorder (recorder.py) coordinates episodes; writer processes (writer.py) subscribe to
the bus and write their own streams. Nothing here runs inside a control loop's process, and
the modules and the bridge do not know the recorder exists. The on-disk format is layout.py's.
"""
