"""Figures of merit for vibration isolation: pure functions of arrays and state-space models.

Nothing here knows about MuJoCo or the plant; :mod:`cvip_sim.control.closed_loop` puts
these together for a run.

Modules
-------
signals           time-domain records (``x`` of shape ``(N, channels)``, time along axis
                  0, at a sample rate in Hz): RMS values, Welch PSDs, reductions in dB
                  against a reference, the weighted objective of thesis 3-2
                  (``e = J a_pl``), band peaks and actuator usage
transmissibility  the H1 transmissibility estimate from records, and the exact one (and
                  the frequency response) of a discrete ``control.StateSpace`` model
loops             the feedback interconnection of a model with a controller, its poles, a
                  stability verdict and the frequency/damping of the modes that dominate a
                  chosen transfer path
"""
