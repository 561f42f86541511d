//! The learner process: ingests transitions, runs SC-Rmax, publishes policies (filled by the distributed-loop issue).
