"""Who drives the other road users: their recordings (:mod:`avctl.road.traffic`, the default), or
SUMO, co-simulated step by step with our car (:mod:`avctl.traffic.sumo`, ``--traffic sumo``)."""
