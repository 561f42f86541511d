//! Rapier physics of the four-link soft snake and the snake MDP (filled by the snake-physics issue).
