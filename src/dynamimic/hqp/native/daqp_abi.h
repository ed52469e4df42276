// The three structs of daqp's C API that daqp_quadprog takes, as daqp 0.11.0 lays them out
// (csrc/include/types.h and api.h of its sdist; MIT License, Copyright (c) 2022 Daniel Arnström).
// The cascade calls the daqp that the `daqp` Python package already loaded (its extension module
// exports the C API), so these must match that version: pyproject.toml pins daqp==0.11.0, and the
// module checks the layout on import by solving a small QP whose answer it knows (_cascade.cpp).
#pragma once

extern "C" {

typedef double c_float;

typedef struct {
    int n;
    int m;
    int ms;
    c_float* H;
    c_float* f;
    c_float* A;       // (m − ms) × n, row-major
    c_float* bupper;  // m: the ms simple bounds first
    c_float* blower;
    int* sense;       // per constraint: 0 inequality, 5 equality (daqp writes its working set here)
    int* break_points;
    int nh;
    int problem_type;
} DAQPProblem;

typedef struct {
    c_float primal_tol;
    c_float dual_tol;
    c_float zero_tol;
    c_float pivot_tol;
    c_float progress_tol;
    int cycle_tol;
    int iter_limit;
    c_float fval_bound;
    c_float eps_prox;
    c_float eta_prox;
    c_float rho_soft;
    c_float rel_subopt;
    c_float abs_subopt;
    c_float sing_tol;
    c_float refactor_tol;
    c_float time_limit;
    c_float w_soft;
    int eq_reduction;
    int presolve;
} DAQPSettings;

typedef struct {
    c_float* x;
    c_float* lam;
    c_float fval;
    c_float soft_slack;
    int exitflag;
    int iter;
    int nodes;
    c_float solve_time;
    c_float setup_time;
} DAQPResult;

typedef void (*daqp_quadprog_fn)(DAQPResult*, DAQPProblem*, DAQPSettings*);
typedef void (*daqp_default_settings_fn)(DAQPSettings*);

}
