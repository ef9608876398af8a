"""The bit-exact Python models of the generated C and the one reduced-plant simulator.

One module per C module, each written from the documented algorithm, not from the C: ``gpi``
(gpi_controller.c), ``trajectory`` (trajectory.c), ``fault`` (fault.c), ``tick`` (the control
tick of climbgen.c: trajectory, controller, fault detection, L298N), ``l298n`` (l298n.c),
``encoder`` (encoder.c), ``experiment`` (experiment.c); ``ints`` holds the 32-bit integer
helpers they share.  ``reduced_plant`` simulates the reduced model A/(s(s+B)) exactly under a
zero-order hold (tests, PIL vectors, identification).  The tests, PIL (sim/pil) and the
identification import them from here.
"""
