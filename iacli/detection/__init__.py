"""Collision detection on logs: the filtered interval detector (:mod:`.detector`), sound
filtering of the bounds (:mod:`.filters`) and events (:mod:`.events`). Library entry point:
:func:`iacli.detect_logs` (:func:`iacli.detection.detector.detect_logs`)."""
