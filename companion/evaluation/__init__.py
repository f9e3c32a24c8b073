"""Fast-time evaluation, beside the product: encounter sets (:mod:`encounters`), the batch
evaluator (:mod:`evaluate`) and plots (:mod:`plots`). Built on the core and the config layer
(scenarios in, :mod:`companion.config.traces` out); nothing of the daemon."""
