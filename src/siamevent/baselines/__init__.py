"""Baseline trackers behind the shared :class:`~siamevent.tracking.base.Tracker` interface.

* :mod:`~siamevent.baselines.siamfc_frames` - SiamFC on clean or N-merged blurred frames;
* :mod:`~siamevent.baselines.mitrokhin` - Mitrokhin et al. 2018 (motion compensation + Kalman);
* :mod:`~siamevent.baselines.opencv_trackers` - OpenCV CSRT / KCF on frames;
* :mod:`~siamevent.baselines.event_frames` - OpenCV CSRT / KCF on accumulated event frames.

Build them by name with :func:`siamevent.evaluation.registry.make_tracker`.
"""
