/* Logging and state checks shared by the C test FMUs of FMI 1.0 and 2.0. Before including it
 * define: the type Instance (with cb.logger, name, logging_on, state, time), state_name(), and
 * STATUS (the standard's status type), STATUS_OK, STATUS_ERROR, LOGGER_ENVIRONMENT(m) (the logger's first
 * argument: the instance in FMI 1.0, the component environment in FMI 2.0). */
#ifndef FOREIGN_INSTANCE_LOG_H
#define FOREIGN_INSTANCE_LOG_H

/* A message through the host's logger; errors always, the rest only with debug logging on.
 * The host may treat the message as a printf format: no '%' goes out. */
static void vsay(const Instance *m, STATUS status, const char *category, const char *format,
                 va_list args)
{
    char text[600];
    if (m == NULL || m->cb.logger == NULL || (status < STATUS_ERROR && !m->logging_on))
        return;
    vsnprintf(text, sizeof text, format, args);
    for (char *c = text; *c; c++)
        if (*c == '%')
            *c = '?';
    m->cb.logger(LOGGER_ENVIRONMENT(m), m->name ? m->name : MODEL_NAME, status, category, text);
}

static void say(const Instance *m, STATUS status, const char *category, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsay(m, status, category, format, args);
    va_end(args);
}

/* STATUS_ERROR, after logging why (category logStatusError). */
static STATUS fail(const Instance *m, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsay(m, STATUS_ERROR, "logStatusError", format, args);
    va_end(args);
    return STATUS_ERROR;
}

/* x in the fewest digits that read back as x (0.3, not 0.29999999999999999) */
typedef struct { char text[32]; } Number;
static Number num(double x)
{
    Number n;
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(n.text, sizeof n.text, "%.*g", digits, x);
        if (strtod(n.text, NULL) == x)
            break;
    }
    return n;
}

static int allowed(const Instance *m, const char *function, int states)
{
    if (m == NULL)
        return 0; /* no instance: nobody to log to */
    if (m->state & states)
        return 1;
    fail(m, "%s: not allowed in state %s of " MODEL_NAME,
        function, state_name(m->state));
    return 0;
}

/* STATUS_OK when a step of size h from t may be taken (finite, h >= 0, t the instance's own
 * time to 1e-9 relative), else STATUS_ERROR, after logging why. */
static STATUS check_step(const Instance *m, const char *function, double t, double h)
{
    if (!isfinite(t) || !isfinite(h) || h < 0.0)
        return fail(m, "%s: step from %s of size %s refused (finite t, h >= 0 needed)",
                    function, num(t).text, num(h).text);
    if (fabs(t - m->time) > 1e-9 * (1.0 + fabs(t)))
        return fail(m, "%s: communication point %s is not " MODEL_NAME "'s time %s",
                    function, num(t).text, num(m->time).text);
    return STATUS_OK;
}

#endif
