"""Operations: the model store, the nightly retrain, active learning and the GP-guided
calibration search (this file imports nothing; each module is loaded when it is used)."""
