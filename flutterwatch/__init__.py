"""FlutterWatch: real-time flight-flutter-test monitoring.

The distribution installs one import package, ``flutterwatch``, whose subpackages are the
repository's top-level folders (``pyproject.toml`` maps them):

=========================  ==========================================================
``flutterwatch.predictor``  prediction (Rodden-Stahl transient strip method), pure numerics
``flutterwatch.simulator``  the simulated flight test (response, turbulence, exciters, sensors)
``flutterwatch.identify``   the identification core (covariance SSI, bands, uncertainty, ERA)
``flutterwatch.service``    the live service: stream contract, pipeline, steps, sinks, recording
``flutterwatch.replay``     the pipeline with an MCAP source and a virtual clock
``flutterwatch.campaign``   many sessions and Monte-Carlo predictions as Dask tasks
``flutterwatch.commands``   the command line (thin: arguments -> configuration -> one call)
=========================  ==========================================================

Lower layers never import higher ones (``tests/test_layering.py`` enforces it with
import-linter): predictor <- simulator, identify <- service <- replay <- campaign <- commands.
"""

__version__ = "0.2.0"
