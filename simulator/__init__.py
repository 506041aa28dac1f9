"""The simulated flight flutter test: the predictor's model flown through a test-point schedule.

Exact discretisation of the aeroelastic state space, Dryden/von Karman turbulence, exciters
(sweeps, dwells, bursts, stick raps), accelerometer chains. Pure numerics: arrays in, arrays out;
publishing and pacing live in ``flutterwatch.service.sources``.
"""
