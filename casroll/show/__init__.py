"""Showing results: figures, animations, the 3-D viewer and the arms' report.

* :mod:`~casroll.show.plots` -- the paper's figures and run summaries;
* :mod:`~casroll.show.animate` -- GIF animations of a run;
* :mod:`~casroll.show.viewer` -- a self-contained 3-D HTML viewer (meshcat);
* :mod:`~casroll.show.arm_geometry` -- what the viewer draws of a URDF arm (its links'
  visual geometry, posed by the chain);
* :mod:`~casroll.show.arm_report` -- joint torques against their limits, singularity measures.
"""
