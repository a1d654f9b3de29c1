"""Loop closure: submaps, a pose graph, and one globally consistent trajectory of a survey.

The filter's trajectory drifts where its scans cannot fix the pose; when the drone comes back
to a place it has mapped, a registration of the two visits measures that drift and a pose
graph spreads its correction over the path in proportion to the filter's own uncertainty.
One job per module (imported from where they are: this package loads nothing heavy):

- :mod:`.submaps`: the run cut into short rigid stretches, each a thinned cloud in its frame;
- :mod:`.edges`: the odometry edges, their covariance composed from the filter's P;
- :mod:`.search`: candidates inside the covariance gate, and the consistency checks;
- :mod:`.place`: a wall-image place descriptor for gates too wide to seed ICP;
- :mod:`.verify`: the registration of two submaps and the tests a closure must pass;
- :mod:`.graph`: open3d's pose-graph optimisation and the per-scan corrections;
- :mod:`.stage`: the stage itself, scan results in, corrected poses out;
- :mod:`.rebuild`: ``map.ply`` and ``occupancy.bt`` again at the corrected poses;
- :mod:`.outputs`: what ``luojia map`` takes from the stage;
- :mod:`.report`: ``report.json["loop_closure"]``.
"""
