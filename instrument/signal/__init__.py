"""Signal conditioning (paper Sec. 4.1): burst detection in an intermittent stream, the
multi-Gaussian parameterization of each burst (Eq. 3) and the regressor's feature vector."""
