"""Training the learned social module (companion.sorts.LearnedSocial) on
TrajAir-format data: samples from scenes (`data`), training and evaluation
against constant velocity (`train`). Uses the planner's public API only;
the planner never imports this package."""
