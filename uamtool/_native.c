/* uamtool._native: the compiled hot paths of the control step and the simulator.
 *
 * Each function here is a line-by-line transcription of a Python reference that stays in the
 * package and is what the tests compare against (see uamtool/native.py):
 *
 *   kernel_evaluate   uamtool.control.tasks.base.task_frame + TaskKernel.evaluate
 *   kernel_assemble   TaskKernel.assemble
 *   gram_full_rank    uamtool.control._robust._gram_full_rank
 *   plant_advance     uamtool.sim.plant.Plant.step (velocity loop, attitude loop, mixer, mj_step)
 *
 * Arguments are float64 C-contiguous buffers checked for size by the Python wrappers (which
 * also check them here, cheaply). Scalar arithmetic follows the Python order of operations.
 * No MuJoCo header is needed: plant_advance gets the addresses of mjModel/mjData and of
 * mj_step, mj_kinematics and mj_comPos from the mujoco package at run time.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define MAXROWS 32
#define MAXN 32

static int need(Py_buffer *b, Py_ssize_t n_doubles, const char *what) {
    if (b->len < n_doubles * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "_native: %s has %zd bytes, needs %zd", what, b->len,
                     n_doubles * (Py_ssize_t)sizeof(double));
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------------------------------- */
/* kernel_evaluate                                                                           */
/* ---------------------------------------------------------------------------------------- */

/* Shepperd's method, w >= 0: uamtool.control.tasks.gripper_orientation.quat_wxyz */
static void quat_wxyz(const double R[9], double q[4]) {
    double r00 = R[0], r01 = R[1], r02 = R[2], r10 = R[3], r11 = R[4], r12 = R[5], r20 = R[6], r21 = R[7],
           r22 = R[8];
    double tr = r00 + r11 + r22, s;
    if (tr > 0.0) {
        s = 2.0 * sqrt(tr + 1.0);
        q[0] = 0.25 * s; q[1] = (r21 - r12) / s; q[2] = (r02 - r20) / s; q[3] = (r10 - r01) / s;
    } else if (r00 > r11 && r00 > r22) {
        s = 2.0 * sqrt(1.0 + r00 - r11 - r22);
        q[0] = (r21 - r12) / s; q[1] = 0.25 * s; q[2] = (r01 + r10) / s; q[3] = (r02 + r20) / s;
    } else if (r11 > r22) {
        s = 2.0 * sqrt(1.0 + r11 - r00 - r22);
        q[0] = (r02 - r20) / s; q[1] = (r01 + r10) / s; q[2] = 0.25 * s; q[3] = (r12 + r21) / s;
    } else {
        s = 2.0 * sqrt(1.0 + r22 - r00 - r11);
        q[0] = (r10 - r01) / s; q[1] = (r02 + r20) / s; q[2] = (r12 + r21) / s; q[3] = 0.25 * s;
    }
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (q[0] < 0.0) n = -n;
    q[0] /= n; q[1] /= n; q[2] /= n; q[3] /= n;
}

/* Layout of the scalar output `kv` (KV_SIZE doubles); uamtool/control/kernel.py reads it. */
enum {
    KV_EP = 0, KV_VT = 3, KV_EO = 6, KV_DE = 9, KV_EC = 10, KV_HAS_C = 12, KV_FOV = 13, KV_EG = 19,
    KV_RE = 21, KV_RGZ = 24, KV_NORMS = 25, KV_SIZE = 30
};

/* kernel_evaluate(nu, rpy, position, q, J_body_ee (6,nu), J_body_cog (3,nu), T_body_ee (4,4),
 *                 p_body_cog (3,), cam (3,4) = [t_bc | R_bc], p_target, q_target, v_target,
 *                 centroid (3,) or empty, T_world_ee (4,4) or empty, params = [sx, sy],
 *                 q_mid (nu,), range (nu,),
 *                 out R (3,3), out arm_blocks (9,nu), out V (3,9), out kv (KV_SIZE,),
 *                 out [e_q, d] (2 nu,)) */
static PyObject *kernel_evaluate(PyObject *self, PyObject *args) {
    int nu;
    Py_buffer b[21];
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "iy*y*y*y*y*y*y*y*y*y*y*y*y*y*y*y*w*w*w*w*w*", &nu, &b[0], &b[1], &b[2], &b[3],
                          &b[4], &b[5], &b[6], &b[7], &b[8], &b[9], &b[10], &b[11], &b[12], &b[13], &b[14], &b[15],
                          &b[16], &b[17], &b[18], &b[19], &b[20]))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t sizes[21] = {3, 3, nu, 6 * nu, 3 * nu, 16, 3, 12, 3, 4, 3, 0, 0, 2, nu, nu, 9, 9 * nu, 27,
                                  KV_SIZE, 2 * nu};
    if (nu < 1 || nu > MAXN - 4) {
        PyErr_SetString(PyExc_ValueError, "_native.kernel_evaluate: bad number of joints");
        goto done;
    }
    for (int i = 0; i < 21; i++)
        if (!need(&b[i], sizes[i], "kernel_evaluate argument")) goto done;
    {
        const double *rpy = b[0].buf, *pos = b[1].buf, *q = b[2].buf, *Jee = b[3].buf, *Jg = b[4].buf,
                     *Tee = b[5].buf, *pg = b[6].buf, *cam = b[7].buf, *pt = b[8].buf, *qt = b[9].buf,
                     *vt = b[10].buf, *cen = b[11].buf, *Tm = b[12].buf, *par = b[13].buf, *qmid = b[14].buf,
                     *rng = b[15].buf;
        double *R = b[16].buf, *blocks = b[17].buf, *V = b[18].buf, *kv = b[19].buf, *eq = b[20].buf;
        int has_c = b[11].len >= 3 * (Py_ssize_t)sizeof(double);
        int has_m = b[12].len >= 16 * (Py_ssize_t)sizeof(double);
        /* task_frame: R = rpy_to_matrix */
        double phi = rpy[0], theta = rpy[1], psi = rpy[2];
        double cf = cos(phi), sf = sin(phi), ct = cos(theta), st = sin(theta), cp = cos(psi), sp = sin(psi);
        R[0] = cp * ct; R[1] = cp * st * sf - sp * cf; R[2] = cp * st * cf + sp * sf;
        R[3] = sp * ct; R[4] = sp * st * sf + cp * cf; R[5] = sp * st * cf - cp * sf;
        R[6] = -st; R[7] = ct * sf; R[8] = ct * cf;
        /* arm_blocks: R @ [J_P^b; J_O^b; J_g^b] block by block */
        for (int blk = 0; blk < 3; blk++) {
            const double *src = blk < 2 ? Jee + 3 * blk * nu : Jg;
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < nu; j++)
                    blocks[(3 * blk + i) * nu + j] =
                        R[3 * i] * src[j] + R[3 * i + 1] * src[nu + j] + R[3 * i + 2] * src[2 * nu + j];
        }
        /* V = R @ [R_e^b, o_e^b | p_g^b | t_bc, R_bc] (3, 9) */
        double M[27];
        for (int i = 0; i < 3; i++) {
            for (int c = 0; c < 4; c++) M[9 * i + c] = Tee[4 * i + c];
            M[9 * i + 4] = pg[i];
            for (int c = 0; c < 4; c++) M[9 * i + 5 + c] = cam[4 * i + c];
        }
        for (int i = 0; i < 3; i++)
            for (int c = 0; c < 9; c++)
                V[9 * i + c] = R[3 * i] * M[c] + R[3 * i + 1] * M[9 + c] + R[3 * i + 2] * M[18 + c];
        const double *V0 = V, *V1 = V + 9, *V2 = V + 18;
        double ox = pos[0], oy = pos[1], oz = pos[2];
        double rex = V0[3], rey = V1[3], rez = V2[3];
        double W[9];
        if (!has_m) {
            for (int c = 0; c < 3; c++) { W[c] = V0[c]; W[3 + c] = V1[c]; W[6 + c] = V2[c]; }
            kv[KV_EP] = pt[0] - ox - rex; kv[KV_EP + 1] = pt[1] - oy - rey; kv[KV_EP + 2] = pt[2] - oz - rez;
        } else {
            for (int i = 0; i < 3; i++)
                for (int c = 0; c < 3; c++) W[3 * i + c] = Tm[4 * i + c];
            kv[KV_EP] = pt[0] - Tm[3]; kv[KV_EP + 1] = pt[1] - Tm[7]; kv[KV_EP + 2] = pt[2] - Tm[11];
        }
        kv[KV_VT] = vt[0]; kv[KV_VT + 1] = vt[1]; kv[KV_VT + 2] = vt[2];
        double qe[4];
        quat_wxyz(W, qe);
        double we = qe[0], xe = qe[1], ye = qe[2], ze = qe[3];
        double wd = qt[0], xd = qt[1], yd = qt[2], zd = qt[3];
        double e0 = we * xd - wd * xe - (yd * ze - zd * ye), e1 = we * yd - wd * ye - (zd * xe - xd * ze),
               e2 = we * zd - wd * ze - (xd * ye - yd * xe);
        double de = we * wd + xe * xd + ye * yd + ze * zd;
        if (de < 0.0) { e0 = -e0; e1 = -e1; e2 = -e2; de = -de; }
        kv[KV_EO] = e0; kv[KV_EO + 1] = e1; kv[KV_EO + 2] = e2; kv[KV_DE] = de;
        for (int i = KV_EC; i < KV_EG; i++) kv[i] = 0.0; /* e_c, has_c, fov_base */
        if (has_c) {
            double tx = V0[5], ty = V1[5], tz = V2[5];
            double dx = cen[0] - ox - tx, dy = cen[1] - oy - ty, dz = cen[2] - oz - tz;
            /* Rc[i][j] = V_i[6 + j] */
            double cx = V0[6] * dx + V1[6] * dy + V2[6] * dz;
            double cy = V0[7] * dx + V1[7] * dy + V2[7] * dz;
            double cz = V0[8] * dx + V1[8] * dy + V2[8] * dz;
            double iz = 1.0 / (cz > 1e-3 ? cz : 1e-3); /* MIN_DEPTH */
            double X = cx * iz, Y = cy * iz;
            double ex = par[0] - X, ey = par[1] - Y;
            double hp[3] = {2.0 * ex * iz, 2.0 * ey * iz, -2.0 * iz * (ex * X + ey * Y)};
            double ho[3] = {-2.0 * (ex * X * Y + ey * (1.0 + Y * Y)), 2.0 * (ex * (1.0 + X * X) + ey * X * Y),
                            -2.0 * (ex * Y - ey * X)};
            double gb[3], go[3];
            const double *Vi[3] = {V0, V1, V2};
            for (int i = 0; i < 3; i++) {
                gb[i] = Vi[i][6] * hp[0] + Vi[i][7] * hp[1] + Vi[i][8] * hp[2];
                go[i] = Vi[i][6] * ho[0] + Vi[i][7] * ho[1] + Vi[i][8] * ho[2];
            }
            double *fb = kv + KV_FOV;
            fb[0] = gb[0]; fb[1] = gb[1]; fb[2] = gb[2];
            fb[3] = go[0] + ty * gb[2] - tz * gb[1];
            fb[4] = go[1] + tz * gb[0] - tx * gb[2];
            fb[5] = go[2] + tx * gb[1] - ty * gb[0];
            kv[KV_EC] = ex; kv[KV_EC + 1] = ey; kv[KV_HAS_C] = 1.0;
        }
        double rgx = V0[4], rgy = V1[4], rgz = V2[4];
        kv[KV_EG] = -rgx; kv[KV_EG + 1] = -rgy;
        kv[KV_RE] = rex; kv[KV_RE + 1] = rey; kv[KV_RE + 2] = rez; kv[KV_RGZ] = rgz;
        double *d = eq + nu;
        for (int j = 0; j < nu; j++) {
            eq[j] = qmid[j] - q[j];
            d[j] = 0.5 - fabs(eq[j]) / rng[j];
        }
        double *ep = kv + KV_EP;
        double eon = sqrt(e0 * e0 + e1 * e1 + e2 * e2);
        kv[KV_NORMS] = sqrt(ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2]);
        kv[KV_NORMS + 1] = eon;
        kv[KV_NORMS + 2] = 2.0 * atan2(eon, de) * (180.0 / 3.141592653589793);
        kv[KV_NORMS + 3] = has_c ? hypot(kv[KV_EC], kv[KV_EC + 1]) : NAN;
        kv[KV_NORMS + 4] = hypot(rgx, rgy);
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int i = 0; i < 21; i++)
        if (b[i].obj) PyBuffer_Release(&b[i]);
    return ret;
}

/* ---------------------------------------------------------------------------------------- */
/* kernel_assemble                                                                           */
/* ---------------------------------------------------------------------------------------- */

/* row codes (uamtool/control/kernel.py _ROW_CODES) */
enum { ROW_POSITION = 0, ROW_ORIENTATION = 1, ROW_FOV = 2, ROW_COG = 3, ROW_JOINTS = 4, ROW_POS_VEC = 5,
       ROW_ORI_VEC = 6 };

/* kernel_assemble(nu, codes (int64, one per named row: code, or 100 + k for joint_limit_<k+1>),
 *                 kv (KV_SIZE,), arm_blocks (9,nu), e_q (nu,), w_l (nu,), mask (nu,) or empty,
 *                 out J (m, 4+nu), out Jbar (m, 2), out value (m,), out ff (m,)) -> m */
static PyObject *kernel_assemble(PyObject *self, PyObject *args) {
    int nu;
    Py_buffer b[10];
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "iy*y*y*y*y*y*w*w*w*w*", &nu, &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &b[6],
                          &b[7], &b[8], &b[9]))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t nrows = b[0].len / (Py_ssize_t)sizeof(long long);
    const long long *codes = b[0].buf;
    int n = 4 + nu;
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < nrows; i++) m += (codes[i] == ROW_POS_VEC || codes[i] == ROW_ORI_VEC) ? 3 : 1;
    if (nu < 1 || nu > MAXN - 4 || m > MAXROWS) {
        PyErr_SetString(PyExc_ValueError, "_native.kernel_assemble: too many rows or joints");
        goto done;
    }
    if (!need(&b[1], KV_SIZE, "kv") || !need(&b[2], 9 * nu, "arm_blocks") || !need(&b[3], nu, "e_q") ||
        !need(&b[4], nu, "w_l") || !need(&b[6], m * n, "J") || !need(&b[7], 2 * m, "Jbar") ||
        !need(&b[8], m, "value") || !need(&b[9], m, "ff"))
        goto done;
    {
        const double *kv = b[1].buf, *blocks = b[2].buf, *eq = b[3].buf, *wl = b[4].buf;
        const double *mask = b[5].len >= nu * (Py_ssize_t)sizeof(double) ? b[5].buf : NULL;
        double *J = b[6].buf, *Jb = b[7].buf, *value = b[8].buf, *ff = b[9].buf;
        double epx = kv[KV_EP], epy = kv[KV_EP + 1], epz = kv[KV_EP + 2];
        double eox = kv[KV_EO], eoy = kv[KV_EO + 1], eoz = kv[KV_EO + 2];
        double rx = kv[KV_RE], ry = kv[KV_RE + 1], rz = kv[KV_RE + 2];
        double X[MAXROWS][15];
        double jrow[MAXROWS][MAXN];
        int is_joint[MAXROWS];
        int r = 0;
        for (Py_ssize_t i = 0; i < nrows; i++) {
            long long code = codes[i];
            double *x = X[r];
            memset(x, 0, sizeof(X[r]));
            is_joint[r] = 0;
            if (code == ROW_POSITION) {
                double ax = -2.0 * epx, ay = -2.0 * epy, az = -2.0 * epz;
                x[0] = ax; x[1] = ay; x[2] = az; x[3] = 2 * (epx * ry - epy * rx);
                x[4] = ax; x[5] = ay; x[6] = az;
                x[13] = 2 * (epy * rz - epz * ry); x[14] = 2 * (epz * rx - epx * rz);
                value[r] = epx * epx + epy * epy + epz * epz;
                ff[r] = 2 * (epx * kv[KV_VT] + epy * kv[KV_VT + 1] + epz * kv[KV_VT + 2]);
                r++;
            } else if (code == ROW_ORIENTATION) {
                double k = -kv[KV_DE];
                double gx = k * eox, gy = k * eoy, gz = k * eoz;
                x[3] = gz; x[7] = gx; x[8] = gy; x[9] = gz; x[13] = gx; x[14] = gy;
                value[r] = eox * eox + eoy * eoy + eoz * eoz;
                ff[r] = 0.0;
                r++;
            } else if (code == ROW_FOV) {
                const double *fb = kv + KV_FOV;
                if (kv[KV_HAS_C] == 0.0) {
                    PyErr_SetString(PyExc_KeyError, "fov row requested without a marker centroid");
                    goto done;
                }
                x[0] = fb[0]; x[1] = fb[1]; x[2] = fb[2]; x[3] = fb[5]; x[13] = fb[3]; x[14] = fb[4];
                value[r] = kv[KV_EC] * kv[KV_EC] + kv[KV_EC + 1] * kv[KV_EC + 1];
                ff[r] = 0.0;
                r++;
            } else if (code == ROW_COG) {
                double ex = kv[KV_EG], ey = kv[KV_EG + 1], rgz = kv[KV_RGZ];
                x[10] = -2 * ex; x[11] = -2 * ey; x[13] = 2 * ey * rgz; x[14] = -2 * ex * rgz;
                value[r] = ex * ex + ey * ey;
                ff[r] = 0.0;
                r++;
            } else if (code == ROW_JOINTS || (code >= 100 && code < 100 + nu)) {
                double acc = 0.0;
                for (int j = 0; j < nu; j++) {
                    double wv = code == ROW_JOINTS ? (mask ? wl[j] * mask[j] : wl[j]) : (j == code - 100 ? wl[j] : 0.0);
                    double we = wv * eq[j];
                    jrow[r][j] = -2.0 * we;
                    acc += eq[j] * we;
                }
                is_joint[r] = 1;
                value[r] = acc;
                ff[r] = 0.0;
                r++;
            } else if (code == ROW_POS_VEC) {
                double S[3][3] = {{0.0, -rz, ry}, {rz, 0.0, -rx}, {-ry, rx, 0.0}};
                for (int a = 0; a < 3; a++) {
                    x = X[r];
                    memset(x, 0, sizeof(X[r]));
                    is_joint[r] = 0;
                    x[a] = -1.0; x[4 + a] = -1.0;
                    x[3] = S[a][2]; x[13] = S[a][0]; x[14] = S[a][1];
                    value[r] = kv[KV_EP + a];
                    ff[r] = kv[KV_VT + a];
                    r++;
                }
            } else if (code == ROW_ORI_VEC) {
                double h = -0.5 * kv[KV_DE];
                double Mo[3][3] = {{h, 0.5 * eoz, -0.5 * eoy}, {-0.5 * eoz, h, 0.5 * eox}, {0.5 * eoy, -0.5 * eox, h}};
                for (int a = 0; a < 3; a++) {
                    x = X[r];
                    memset(x, 0, sizeof(X[r]));
                    is_joint[r] = 0;
                    x[3] = Mo[a][2]; x[7] = Mo[a][0]; x[8] = Mo[a][1]; x[9] = Mo[a][2];
                    x[13] = Mo[a][0]; x[14] = Mo[a][1];
                    value[r] = kv[KV_EO + a];
                    ff[r] = 0.0;
                    r++;
                }
            } else {
                PyErr_Format(PyExc_KeyError, "unknown task row code %lld", code);
                goto done;
            }
        }
        for (int a = 0; a < r; a++) {
            double *Ja = J + a * n;
            for (int c = 0; c < 4; c++) Ja[c] = X[a][c];
            if (is_joint[a]) {
                for (int j = 0; j < nu; j++) Ja[4 + j] = jrow[a][j];
            } else {
                for (int j = 0; j < nu; j++) {
                    double acc = 0.0;
                    for (int k = 0; k < 9; k++) acc += X[a][4 + k] * blocks[k * nu + j];
                    Ja[4 + j] = acc;
                }
            }
            Jb[2 * a] = X[a][13];
            Jb[2 * a + 1] = X[a][14];
        }
        ret = PyLong_FromLong(r);
    }
done:
    for (int i = 0; i < 10; i++)
        if (b[i].obj) PyBuffer_Release(&b[i]);
    return ret;
}

/* ---------------------------------------------------------------------------------------- */
/* gram_full_rank                                                                            */
/* ---------------------------------------------------------------------------------------- */

/* gram_full_rank(J (m,n), Jbar (m,2), r (m,), mu0, w (2,), ss, ncomp, clamp (NaN: none), eps,
 *                dmax, rtol, out v (n,), out L (m,m), out info (4 m: per row a of the lower
 *                levels and row 0 for level 0: s, damped, clamped, contribution norm)) -> bool
 * False: the Gram matrix is not positive definite or a pivot is dependent (use the SVD path). */
static PyObject *gram_full_rank(PyObject *self, PyObject *args) {
    Py_buffer bJ = {0}, bJb = {0}, br = {0}, bw = {0}, bv = {0}, bL = {0}, binfo = {0};
    int m, n, mu0, ss, ncomp;
    double clamp, eps, dmax, rtol;
    if (!PyArg_ParseTuple(args, "iiy*y*y*iy*iiddddw*w*w*", &m, &n, &bJ, &bJb, &br, &mu0, &bw, &ss, &ncomp, &clamp,
                          &eps, &dmax, &rtol, &bv, &bL, &binfo))
        return NULL;
    PyObject *ret = NULL;
    int ok = 0;
    if (m < 1 || m > MAXROWS || n < 1 || n > MAXN || mu0 < 1 || mu0 > m) {
        PyErr_SetString(PyExc_ValueError, "_native.gram_full_rank: bad sizes");
        goto done;
    }
    if (!need(&bJ, m * n, "J") || !need(&bJb, 2 * m, "Jbar") || !need(&br, m, "r") || !need(&bw, 2, "w") ||
        !need(&bv, n, "v") || !need(&bL, m * m, "L") || !need(&binfo, 4 * (m - mu0 + 1), "info"))
        goto done;
    {
        const double *J = bJ.buf, *Jbar = bJb.buf, *r = br.buf, *w = bw.buf;
        double *v = bv.buf, *L = bL.buf, *info = binfo.buf;
        double G[MAXROWS][MAXROWS];
        for (int a = 0; a < m; a++)
            for (int c = 0; c <= a; c++) {
                double acc = 0.0;
                for (int k = 0; k < n; k++) acc += J[a * n + k] * J[c * n + k];
                G[a][c] = G[c][a] = acc;
            }
        /* Cholesky G = L L^T (lower) */
        memset(L, 0, sizeof(double) * m * m);
        for (int a = 0; a < m; a++) {
            for (int c = 0; c < a; c++) {
                double acc = G[a][c];
                for (int k = 0; k < c; k++) acc -= L[a * m + k] * L[c * m + k];
                L[a * m + c] = acc / L[c * m + c];
            }
            double dd = G[a][a];
            for (int k = 0; k < a; k++) dd -= L[a * m + k] * L[a * m + k];
            if (!(dd > 0.0)) goto verdict;
            L[a * m + a] = sqrt(dd);
        }
        double tol = rtol > 1e-7 ? rtol : 1e-7;
        tol *= tol;
        double dn[MAXROWS];
        for (int a = 0; a < m; a++) {
            double da = 1.0 / sqrt(G[a][a]);
            for (int c = 0; c <= a; c++) L[a * m + c] *= da;
            if (L[a * m + a] * L[a * m + a] <= tol) goto verdict;
            dn[a] = da;
        }
        double rn[MAXROWS], g1s[MAXROWS], g2s[MAXROWS], beta[MAXROWS];
        for (int a = 0; a < m; a++) rn[a] = r[a] * dn[a];
        int comp = ncomp > 0;
        double bb = 0.0;
        for (int a = 0; a < mu0; a++) {
            const double *La = L + a * m;
            double x = rn[a], g1 = Jbar[2 * a] * dn[a], g2 = Jbar[2 * a + 1] * dn[a];
            for (int c = 0; c < a; c++) {
                x -= La[c] * beta[c];
                g1 -= La[c] * g1s[c];
                g2 -= La[c] * g2s[c];
            }
            beta[a] = x / La[a];
            g1s[a] = comp ? g1 / La[a] : 0.0;
            g2s[a] = comp ? g2 / La[a] : 0.0;
            bb += beta[a] * beta[a];
        }
        if (mu0 == 1) { /* level 0's smallest singular value (_smallest_singular_value); NaN: the caller's SVD */
            info[0] = L[0];
        } else if (mu0 == 2) {
            double g00 = L[0] * L[0], g01 = L[m] * L[0], g11 = L[m] * L[m] + L[m + 1] * L[m + 1];
            double tr = g00 + g11, det = g00 * g11 - g01 * g01, disc = tr * tr - 4.0 * det;
            double lam = 0.5 * (tr - sqrt(disc > 0.0 ? disc : 0.0));
            info[0] = sqrt(lam > 0.0 ? lam : 0.0);
        } else {
            info[0] = NAN;
        }
        info[1] = 0.0; info[2] = 0.0; info[3] = sqrt(bb);
        for (int a = mu0; a < m; a++) {
            const double *La = L + a * m;
            double s = La[a], gain;
            int damped = 0, clamped = 0;
            if (s < eps) {
                gain = s / (s * s + (1.0 - (s / eps) * (s / eps)) * dmax * dmax);
                damped = 1;
            } else {
                gain = 1.0 / s;
            }
            double ri = rn[a];
            if (ss)
                for (int c = 0; c < a; c++) ri -= La[c] * beta[c];
            double b_a = gain * ri;
            if (!isnan(clamp) && fabs(b_a) > clamp) {
                b_a = copysign(clamp, b_a);
                clamped = 1;
            }
            beta[a] = b_a;
            if (a - mu0 + 1 < ncomp) {
                double g1 = Jbar[2 * a] * dn[a], g2 = Jbar[2 * a + 1] * dn[a];
                for (int c = 0; c < a; c++) {
                    g1 -= La[c] * g1s[c];
                    g2 -= La[c] * g2s[c];
                }
                g1s[a] = gain * g1;
                g2s[a] = gain * g2;
            } else {
                g1s[a] = g2s[a] = 0.0;
            }
            double *inf = info + 4 * (a - mu0 + 1);
            inf[0] = s; inf[1] = damped; inf[2] = clamped; inf[3] = fabs(b_a);
        }
        double y[MAXROWS];
        for (int a = m - 1; a >= 0; a--) {
            double acc = beta[a] - g1s[a] * w[0] - g2s[a] * w[1];
            for (int c = a + 1; c < m; c++) acc -= L[c * m + a] * y[c];
            y[a] = acc / L[a * m + a];
        }
        for (int k = 0; k < n; k++) v[k] = 0.0;
        for (int a = 0; a < m; a++) {
            double ya = y[a] * dn[a];
            for (int k = 0; k < n; k++) v[k] += ya * J[a * n + k];
        }
        ok = 1;
    }
verdict:
    ret = PyBool_FromLong(ok);
done:
    PyBuffer_Release(&bJ); PyBuffer_Release(&bJb); PyBuffer_Release(&br); PyBuffer_Release(&bw);
    PyBuffer_Release(&bv); PyBuffer_Release(&bL); PyBuffer_Release(&binfo);
    return ret;
}

/* ---------------------------------------------------------------------------------------- */
/* plant_advance                                                                             */
/* ---------------------------------------------------------------------------------------- */

typedef void (*mj_fn)(const void *m, void *d);

/* flight controller state (uamtool.sim.flight.FlightController.state_array) */
enum { FS_PREF = 0, FS_VREF = 3, FS_VCMD = 6, FS_WZ = 9, FS_YAW = 10, FS_INT0 = 11, FS_INT1 = 12, FS_RDES = 13,
       FS_COLL = 22, FS_SAT = 23, FS_MAXT = 24, FS_SIZE = 25 };
/* parameters (FlightController.param_array): gains, then the rest */
enum { FP_KPOS = 0, FP_KVEL, FP_AHMAX, FP_MAXPOS, FP_MAXACC, FP_KATT, FP_KRATE, FP_KINT, FP_KYAW, FP_KYAWR, FP_MAXINT,
       FP_MASS, FP_WEIGHT, FP_DT, FP_EVERY, FP_NROT, FP_J, FP_MIX = FP_J + 9 };

static void velocity_loop(double *s, const double *p, const double *pos, const double *vel, const double *R,
                          double dt) {
    double *pref = s + FS_PREF, *vref = s + FS_VREF, *vcmd = s + FS_VCMD;
    double dv0 = vcmd[0] - vref[0], dv1 = vcmd[1] - vref[1], dv2 = vcmd[2] - vref[2];
    double n = sqrt(dv0 * dv0 + dv1 * dv1 + dv2 * dv2);
    double step = p[FP_MAXACC] * dt;
    if (n <= step) {
        vref[0] = vcmd[0]; vref[1] = vcmd[1]; vref[2] = vcmd[2];
    } else {
        double k = step / n;
        vref[0] = vref[0] + dv0 * k; vref[1] = vref[1] + dv1 * k; vref[2] = vref[2] + dv2 * k;
    }
    double err[3];
    for (int i = 0; i < 3; i++) {
        pref[i] = pref[i] + vref[i] * dt;
        err[i] = pref[i] - pos[i];
    }
    n = sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2]);
    if (n > p[FP_MAXPOS]) {
        double k = p[FP_MAXPOS] / n;
        for (int i = 0; i < 3; i++) {
            err[i] *= k;
            pref[i] = pos[i] + err[i];
        }
    }
    s[FS_YAW] += s[FS_WZ] * dt;
    double a[3];
    for (int i = 0; i < 3; i++) a[i] = p[FP_KPOS] * err[i] + p[FP_KVEL] * (vref[i] - vel[i]);
    double ah = sqrt(a[0] * a[0] + a[1] * a[1]);
    if (ah > p[FP_AHMAX]) {
        double k = p[FP_AHMAX] / ah;
        a[0] *= k; a[1] *= k;
    }
    double mass = p[FP_MASS];
    double fx = mass * a[0], fy = mass * a[1], fz = mass * (a[2] + 9.81);
    double nf = sqrt(fx * fx + fy * fy + fz * fz);
    double b3[3] = {fx / nf, fy / nf, fz / nf};
    double c = cos(s[FS_YAW]), sn = sin(s[FS_YAW]);
    double b2[3] = {-b3[2] * sn, b3[2] * c, b3[0] * sn - b3[1] * c};
    double n2 = sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2]);
    b2[0] /= n2; b2[1] /= n2; b2[2] /= n2;
    double b1[3] = {b2[1] * b3[2] - b2[2] * b3[1], b2[2] * b3[0] - b2[0] * b3[2], b2[0] * b3[1] - b2[1] * b3[0]};
    double *Rd = s + FS_RDES;
    for (int i = 0; i < 3; i++) {
        Rd[3 * i] = b1[i]; Rd[3 * i + 1] = b2[i]; Rd[3 * i + 2] = b3[i];
    }
    s[FS_COLL] = fx * R[2] + fy * R[5] + fz * R[8];
}

/* the rotor thrusts into f; returns 1 if saturated */
static int attitude_loop(double *s, const double *p, const double *r, const double *w, const double *tff,
                         double dt, int nrot, double *f) {
    const double *Rd = s + FS_RDES;
    double d00 = Rd[0], d01 = Rd[1], d02 = Rd[2], d10 = Rd[3], d11 = Rd[4], d12 = Rd[5], d20 = Rd[6], d21 = Rd[7],
           d22 = Rd[8];
    double r00 = r[0], r01 = r[1], r02 = r[2], r10 = r[3], r11 = r[4], r12 = r[5], r20 = r[6], r21 = r[7],
           r22 = r[8];
    double m01 = d00 * r01 + d10 * r11 + d20 * r21;
    double m02 = d00 * r02 + d10 * r12 + d20 * r22;
    double m10 = d01 * r00 + d11 * r10 + d21 * r20;
    double m12 = d01 * r02 + d11 * r12 + d21 * r22;
    double m20 = d02 * r00 + d12 * r10 + d22 * r20;
    double m21 = d02 * r01 + d12 * r11 + d22 * r21;
    double m22 = d02 * r02 + d12 * r12 + d22 * r22;
    double e0 = 0.5 * (m21 - m12), e1 = 0.5 * (m02 - m20), e2 = 0.5 * (m10 - m01);
    double wz = s[FS_WZ];
    double w0 = w[0], w1 = w[1], w2 = w[2];
    double ew0 = w0 - m20 * wz, ew1 = w1 - m21 * wz, ew2 = w2 - m22 * wz;
    double lim = p[FP_MAXINT];
    double i0 = s[FS_INT0] + e0 * dt, i1 = s[FS_INT1] + e1 * dt;
    i0 = fmin(lim, fmax(-lim, i0));
    i1 = fmin(lim, fmax(-lim, i1));
    s[FS_INT0] = i0; s[FS_INT1] = i1;
    double a0 = -p[FP_KATT] * e0 - p[FP_KRATE] * ew0 - p[FP_KINT] * i0;
    double a1 = -p[FP_KATT] * e1 - p[FP_KRATE] * ew1 - p[FP_KINT] * i1;
    double a2 = -p[FP_KYAW] * e2 - p[FP_KYAWR] * ew2;
    const double *J = p + FP_J;
    double jw0 = J[0] * w0 + J[1] * w1 + J[2] * w2;
    double jw1 = J[3] * w0 + J[4] * w1 + J[5] * w2;
    double jw2 = J[6] * w0 + J[7] * w1 + J[8] * w2;
    double t0 = J[0] * a0 + J[1] * a1 + J[2] * a2 + w1 * jw2 - w2 * jw1;
    double t1 = J[3] * a0 + J[4] * a1 + J[5] * a2 + w2 * jw0 - w0 * jw2;
    double t2 = J[6] * a0 + J[7] * a1 + J[8] * a2 + w0 * jw1 - w1 * jw0;
    t0 = t0 + tff[0]; t1 = t1 + tff[1]; t2 = t2 + tff[2];
    double c = s[FS_COLL], hi = s[FS_MAXT];
    const double *mix = p + FP_MIX;
    int sat = 0;
    for (int k = 0; k < nrot; k++) {
        const double *mk = mix + 4 * k;
        f[k] = mk[0] * c + mk[1] * t0 + mk[2] * t1 + mk[3] * t2;
        if (f[k] < 0.0 || f[k] > hi) sat = 1;
    }
    if (sat)
        for (int k = 0; k < nrot; k++) f[k] = fmin(hi, fmax(0.0, f[k]));
    return sat;
}

/* plant_advance(m_addr, d_addr, mj_step1, mj_step2, base_id, nsteps, step_count,
 *               qpos, qvel, ctrl, xmat, subtree_com, sensordata, params, fstate,
 *               snap_at (int64 step offsets, increasing), out snaps (len(snap_at), nq+nv+ns))
 *   -> saturated steps.
 * Each step is Plant.step: mj_step1 (kinematics, CoM, velocities at the current state), the
 * velocity loop every FP_EVERY steps (counting from step_count), the attitude loop with the
 * arm's CoG torque feed-forward, mj_step2. A snapshot [qpos, qvel, sensordata] is taken
 * before the step whose offset is listed (offset nsteps: after the last). */
static PyObject *plant_advance(PyObject *self, PyObject *args) {
    unsigned long long m_addr, d_addr, f_step1, f_step2;
    int base, nsteps;
    long long count;
    Py_buffer b[10];
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "KKKKiiLw*w*w*y*y*y*y*w*y*w*", &m_addr, &d_addr, &f_step1, &f_step2, &base,
                          &nsteps, &count, &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &b[6], &b[7], &b[8], &b[9]))
        return NULL;
    PyObject *ret = NULL;
    double *qpos = b[0].buf, *qvel = b[1].buf, *ctrl = b[2].buf;
    const double *xmat = b[3].buf, *com = b[4].buf, *sens = b[5].buf, *p = b[6].buf;
    double *s = b[7].buf;
    const long long *snap_at = b[8].buf;
    double *snaps = b[9].buf;
    Py_ssize_t nq = b[0].len / 8, nv = b[1].len / 8, ns = b[5].len / 8;
    Py_ssize_t nsnap = b[8].len / (Py_ssize_t)sizeof(long long), row = nq + nv + ns;
    if (!need(&b[6], FP_MIX, "params") || !need(&b[7], FS_SIZE, "flight state")) goto done;
    int nrot = (int)p[FP_NROT], every = (int)p[FP_EVERY];
    if (nrot < 1 || nrot > 16 || every < 1 || !need(&b[6], FP_MIX + 4 * nrot, "params") ||
        !need(&b[3], 9 * (base + 1), "xmat") || !need(&b[4], 3 * (base + 1), "subtree_com") ||
        !need(&b[2], nrot, "ctrl") || !need(&b[9], nsnap * row, "snaps") || nq < 7 || nv < 6) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "_native.plant_advance: bad sizes");
        goto done;
    }
    for (Py_ssize_t i = 0; i < nsnap; i++)
        if (snap_at[i] < (i ? snap_at[i - 1] : 0) || snap_at[i] > nsteps) {
            PyErr_SetString(PyExc_ValueError, "_native.plant_advance: snapshot offsets must increase within 0..nsteps");
            goto done;
        }
    {
        mj_fn step1 = (mj_fn)(uintptr_t)f_step1, step2 = (mj_fn)(uintptr_t)f_step2;
        const void *m = (const void *)(uintptr_t)m_addr;
        void *d = (void *)(uintptr_t)d_addr;
        double dt = p[FP_DT], weight = p[FP_WEIGHT];
        long sat_steps = 0;
        Py_ssize_t next_snap = 0;
        double f[16];
        for (int k = 0; k <= nsteps; k++) {
            while (next_snap < nsnap && snap_at[next_snap] == k) {
                double *out = snaps + next_snap * row;
                memcpy(out, qpos, nq * sizeof(double));
                memcpy(out + nq, qvel, nv * sizeof(double));
                memcpy(out + nq + nv, sens, ns * sizeof(double));
                next_snap++;
            }
            if (k == nsteps) break;
            step1(m, d);
            const double *R = xmat + 9 * base;
            if ((count + k) % every == 0) velocity_loop(s, p, qpos, qvel, R, dt * every);
            double cx = com[3 * base] - qpos[0], cy = com[3 * base + 1] - qpos[1];
            double tx = cy * weight, ty = -cx * weight;
            double tff[3] = {R[0] * tx + R[3] * ty, R[1] * tx + R[4] * ty, R[2] * tx + R[5] * ty};
            int sat = attitude_loop(s, p, R, qvel + 3, tff, dt, nrot, f);
            s[FS_SAT] = sat;
            sat_steps += sat;
            for (int r = 0; r < nrot; r++) ctrl[r] = f[r];
            step2(m, d);
        }
        ret = PyLong_FromLong(sat_steps);
    }
done:
    for (int i = 0; i < 10; i++)
        if (b[i].obj) PyBuffer_Release(&b[i]);
    return ret;
}

static PyMethodDef methods[] = {
    {"kernel_evaluate", kernel_evaluate, METH_VARARGS, "TaskKernel.evaluate (see uamtool/_native.c)"},
    {"kernel_assemble", kernel_assemble, METH_VARARGS, "TaskKernel.assemble (see uamtool/_native.c)"},
    {"gram_full_rank", gram_full_rank, METH_VARARGS, "_robust._gram_full_rank (see uamtool/_native.c)"},
    {"plant_advance", plant_advance, METH_VARARGS, "Plant.step, n times (see uamtool/_native.c)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_native",
                                    "Compiled hot paths of uamtool (references in Python)", -1, methods};

PyMODINIT_FUNC PyInit__native(void) { return PyModule_Create(&module); }
