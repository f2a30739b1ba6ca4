"""From a Kinect (or a recording of one) to registered RGB-D frames (thesis chapter 3).

One module per step; import the one you need (this package imports nothing heavy itself):

=================  ==========================================================================
module             responsibility
=================  ==========================================================================
``sources``        :class:`~nyud.capture.sources.FrameSource` implementations: live Kinect
                   (libfreenect), replay of a raw dump, the synthetic generator
``recorder``       ``nyud record``: a source into a crash-safe NYU raw dump
``reader``         tolerant scanning and decoding of raw dumps (real NYU ones and ours)
``sync``           the NYU toolbox's frame synchronisation (``get_synched_frames.m``)
``selection``      which synchronised frames to keep: every k seconds, NYU V2's "at most 3
                   distinct viewpoints", blur rejection, the labelled subset
``frames``         the extracted-frame files ``FRAMES/<scene>/<stem>.npz`` + ``.json``
``extract``        ``nyud extract``: scan, sync, select, register and write, scene by scene
                   on dask
``calibration``    ``nyud calibrate``: RGB/IR intrinsics and stereo extrinsics from
                   checkerboards (OpenCV)
``registration``   depth-to-RGB registration as the NYU toolbox does it
``fill``           depth in-painting (colorization, cross-bilateral)
=================  ==========================================================================
"""
