//! Reading and writing pose graphs (g2o and TORO 2D).
