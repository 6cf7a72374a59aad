"""The decision engine: one warehouse's live state + its policy, and the service that serves many."""
