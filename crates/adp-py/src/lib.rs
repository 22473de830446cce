//! Python bindings of adp: the `adp._adp` extension module of the `adp-py` wheel.
