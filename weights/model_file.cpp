namespace dvr {}
