# Fig. 4: the cart force saturates at 0.3554 N (49 % of the reference peak).
force_limit: 0.3554
