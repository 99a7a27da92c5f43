// One function per subcommand; each parses its own arguments and returns the process exit code.
#pragma once

namespace covlm::cli {

int RunSynth(int argc, char** argv);
int RunInspect(int argc, char** argv);
int RunBuild(int argc, char** argv);
int RunStats(int argc, char** argv);
int RunExport(int argc, char** argv);
int RunReview(int argc, char** argv);
int RunAudit(int argc, char** argv);
int RunEval(int argc, char** argv);
int RunDrafts(int argc, char** argv);
int RunEvalModel(int argc, char** argv);   // covlm eval run
int RunEvalReport(int argc, char** argv);  // covlm eval report

}  // namespace covlm::cli
