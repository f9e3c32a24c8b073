"""Fast-time evaluation, beside the product: encounter sets (:mod:`encounters`), the batch
evaluator (:mod:`evaluate`), ground-truth traces (:mod:`traces`) and plots (:mod:`plots`).
Built on the core and the config schema; nothing of the daemon."""
