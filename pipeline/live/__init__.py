"""On the cell's wires: the sensor's and the controller's streams read as they come (RDT, RTDE, a recording
being written), the causal engine run on them sample by sample, alarms out within milliseconds, every watch
recorded; and a recorded log served over the same protocols to rehearse and test a guard.

May import: ``ftcollide.top`` (the run's options and its report), ``ftcollide.report``, ``ftcollide.stages``,
``ftcollide.io``, ``ftcollide.robot`` and ``ftcollide.base``.
"""
