"""Generated motion and sentences for `motionscribe demo`, the benchmarks and the tests.

Not part of the learner: the core (`app.motion`, `app.learning`) never imports it.
"""
