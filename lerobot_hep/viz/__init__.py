"""Visualization of HEP episodes, policies and training (rerun recordings, matplotlib plots).

Modules (each imports rerun / matplotlib only inside its functions, so ``import lerobot_hep.viz`` stays light):

* :mod:`lerobot_hep.viz.rerun_log`: pure array helpers (heatmap thresholding, colours, poses) and the functions
  that log a cloud, the end-effector pose and trajectory, keyframes, a keypose heatmap, an action chunk and camera
  images to a rerun recording on the ``frame`` timeline.
* :mod:`lerobot_hep.viz.visualize`: ``hep-visualize`` / ``python -m lerobot_hep.viz.visualize``: a dataset episode,
  or a live sim rollout of the scripted expert or of a checkpoint, to an ``.rrd`` file or a viewer.
* :mod:`lerobot_hep.viz.eval_recorder`: :class:`PolicyRecorder` (logs what a policy sees and plans, heatmaps
  included) and ``python -m lerobot_hep.viz.eval_recorder --rrd out.rrd <lerobot-eval arguments>``, which runs
  lerobot-eval's own rollout loop with the recorder attached.
* :mod:`lerobot_hep.viz.plots`: training curves and success-vs-demos figures (Agg backend, PNG).
"""
