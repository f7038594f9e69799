/* fmi_sweep.c: one sweep of the master over FMI 2.0 co-simulation FMUs, compiled (railcosim.orchestrator.fast_sweep).
 *
 * What MasterAlgorithm._sweep and Jacobi.step do per component, in the same order, for a system whose every
 * component is an FMU with Real connections only: its inputs gathered from the interface vector (the newest
 * values, or the values at t_n for the sampled ones), fmi2SetReal, fmi2DoStep, fmi2GetReal, the outputs
 * checked finite and scattered into the interface vector. The FMUs' own functions are called through the
 * pointers the host resolved (fmpy's FMU2Slave), as the Python path calls them.
 *
 * railcosim_fmi_sweep(s) runs from component s->at_comp, phase s->at_phase (0 set, 1 step, 2 get, 3 the outputs
 * read) and returns
 *   0  the sweep is done;
 *   1  a call returned a status other than fmi2OK: s->at_comp, s->at_phase say which, s->status what; nothing
 *      after it was done (the caller handles the status as the Python path does, and may resume at the next
 *      phase);
 *   2  an output of s->at_comp is not finite (phase 3; nothing of that component was scattered).
 * No memory is allocated; nothing is kept between calls. */
#include <math.h>
#include <stddef.h>

typedef ptrdiff_t idx_t;
typedef int (*set_real_fn)(void*, const unsigned int*, size_t, const double*);
typedef int (*get_real_fn)(void*, const unsigned int*, size_t, double*);
typedef int (*do_step_fn)(void*, double, double, int);

typedef struct {
    void* instance;          /* fmi2Component */
    set_real_fn set_real;
    do_step_fn do_step;
    get_real_fn get_real;
    const unsigned int* vr_in;
    double* buf_in;           /* [n_in] the values given to fmi2SetReal */
    const idx_t* in_idx;      /* [n_in] positions in the interface vector */
    const unsigned char* in_sampled; /* [n_in] 1: the value at t_n (u_start) */
    const unsigned int* vr_out;
    double* buf_out;          /* [n_out] the values read by fmi2GetReal */
    const idx_t* out_idx;     /* [n_conn] positions in the interface vector of the connected outputs */
    long long n_in, n_out, n_conn;
    int kind;                 /* 0 no sampled input, 1 all sampled, 2 some: MasterAlgorithm._sampled_kind */
    int pad_;
} SweepComp;

typedef struct {
    SweepComp* comps;
    long long n_comp;
    double t, h;
    const double* u_in;       /* the newest values (Gauss-Seidel: the vector written; Jacobi: the predicted one) */
    const double* u_start;    /* the interface at t_n (sampled inputs); NULL: every input from u_in */
    double* u_out;            /* where the outputs go */
    long long at_comp;
    int at_phase;
    int status;
} Sweep;

int railcosim_fmi_sweep(Sweep* s) {
    for (long long i = s->at_comp; i < s->n_comp; i++) {
        SweepComp* c = s->comps + i;
        int phase = i == s->at_comp ? s->at_phase : 0;
        int st;
        s->at_comp = i;
        if (phase <= 0) {
            if (c->n_in > 0) {
                const int kind = s->u_start != NULL ? c->kind : 0;
                for (long long j = 0; j < c->n_in; j++) {
                    const int start = kind == 1 || (kind == 2 && c->in_sampled[j]);
                    c->buf_in[j] = (start ? s->u_start : s->u_in)[c->in_idx[j]];
                }
                st = c->set_real(c->instance, c->vr_in, (size_t)c->n_in, c->buf_in);
                if (st != 0) {
                    s->at_phase = 0;
                    s->status = st;
                    return 1;
                }
            }
        }
        if (phase <= 1) {
            st = c->do_step(c->instance, s->t, s->h, 0);
            if (st != 0) {
                s->at_phase = 1;
                s->status = st;
                return 1;
            }
        }
        if (c->n_out <= 0) continue;
        if (phase <= 2) {
            st = c->get_real(c->instance, c->vr_out, (size_t)c->n_out, c->buf_out);
            if (st != 0) {
                s->at_phase = 2;
                s->status = st;
                return 1;
            }
        }
        /* phase 3: the connected outputs checked and scattered */
        for (long long j = 0; j < c->n_conn; j++)
            if (!isfinite(c->buf_out[j])) {
                s->at_phase = 3;
                s->status = 0;
                return 2;
            }
        for (long long j = 0; j < c->n_conn; j++) s->u_out[c->out_idx[j]] = c->buf_out[j];
    }
    s->at_comp = s->n_comp;
    s->at_phase = 0;
    s->status = 0;
    return 0;
}
